"""A video of the first episode of a closed-loop run, through gymnasium's ``RecordVideo`` wrapper.

``RecordVideo`` needs moviepy, and the classic-control tasks draw their frames with pygame; both come
with the ``video`` extra (``pip install "dsqn-sdk[video]"``). Rendering to ``rgb_array`` does not
touch the dynamics, so a rendered run gives the same rewards as one without.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import gymnasium as gym

from ..tasks import TaskError, env_factory

INSTALL_HINT = 'pip install "dsqn-sdk[video]" (moviepy and pygame)'
_PREFIX = "episode"


class VideoUnavailable(RuntimeError):
    """The video cannot be made here (a missing optional dependency, a task that cannot render)."""


def check_video_support(env_id: str) -> None:
    """Raise :class:`VideoUnavailable` naming what is missing, before anything runs."""
    try:
        import moviepy  # noqa: F401  (RecordVideo imports it when it writes)
    except ImportError:
        raise VideoUnavailable(f"a video needs moviepy: {INSTALL_HINT}") from None
    try:
        env = env_factory(env_id, render_mode="rgb_array")()
    except (TaskError, gym.error.Error) as exc:
        raise VideoUnavailable(f"cannot make '{env_id}' with rgb_array rendering: {exc}") from None
    try:
        env.reset(seed=0)
        frame = env.render()
    except gym.error.DependencyNotInstalled as exc:
        raise VideoUnavailable(f"'{env_id}' cannot draw frames here ({exc}): {INSTALL_HINT}") from None
    finally:
        env.close()
    if frame is None:
        raise VideoUnavailable(f"'{env_id}' renders no rgb_array frames")


def recording_env_factory(env_id: str, folder: Path) -> Callable[[], gym.Env]:
    """Environments of ``env_id`` whose first episode is recorded into ``folder``."""
    make_rendering = env_factory(env_id, render_mode="rgb_array")

    def make() -> gym.Env:
        return gym.wrappers.RecordVideo(make_rendering(), video_folder=str(folder), name_prefix=_PREFIX,
                                        episode_trigger=lambda index: index == 0, disable_logger=True)
    return make


@contextmanager
def first_episode_video(env_id: str, target: str | os.PathLike[str]) -> Iterator[Callable[[], gym.Env]]:
    """Yield an environment factory; on a clean exit the first episode's video replaces ``target``.

    The frames are written into a hidden folder beside ``target`` and the finished file is renamed
    into place, so an interrupted run leaves neither a partial video nor the folder behind.
    """
    target = Path(target)
    scratch = Path(tempfile.mkdtemp(prefix=".qsnn-video-", dir=target.parent))
    frames = scratch / "frames"  # RecordVideo makes it (it warns about a folder that exists already)
    try:
        yield recording_env_factory(env_id, frames)
        produced = frames / f"{_PREFIX}-episode-0.mp4"
        if not produced.exists():
            raise VideoUnavailable(f"RecordVideo wrote no video into {frames}")
        os.replace(produced, target)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
