"""qsnn run --render: a video of the first episode through gymnasium's RecordVideo."""

from __future__ import annotations

import builtins
import subprocess

import pytest
from click.testing import CliRunner

from dsqn_sdk.cli.main import cli
from dsqn_sdk.runner import run_model
from dsqn_sdk.runner.video import VideoUnavailable, check_video_support

pytest.importorskip("moviepy", reason="the video extra (moviepy) is not installed")
pytest.importorskip("pygame", reason="the video extra (pygame) is not installed")


def _frames(path) -> int:
    """Frames in an .mp4, counted by the ffmpeg binary that imageio-ffmpeg ships."""
    import imageio_ffmpeg

    frames, _ = imageio_ffmpeg.count_frames_and_secs(str(path))
    return frames


def test_render_writes_the_first_episode_and_leaves_the_rewards_alone(tmp_path):
    video = tmp_path / "cartpole.mp4"
    plain = run_model("cartpole", "emulator", episodes=2, seed=3)
    rendered = run_model("cartpole", "emulator", episodes=2, seed=3, render=video)
    assert [e.reward for e in rendered.episodes] == [e.reward for e in plain.episodes]
    assert rendered.video == str(video)
    # one frame for the reset plus one per step of episode 0 only (RecordVideo's episode trigger)
    assert _frames(video) == rendered.episodes[0].steps + 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cartpole.mp4"]  # no frame folder left behind


def test_cli_render_and_its_refusals(tmp_path):
    video = tmp_path / "a.mp4"
    res = CliRunner().invoke(cli, ["run", "cartpole", "--episodes", "1", "--render", str(video), "--json"])
    assert res.exit_code == 0, res.output
    assert video.stat().st_size > 0
    for args, message in [
        (["run", "cartpole", "--render", str(tmp_path / "b.mp4"), "--num-envs", "4"], "one environment"),
        (["run", "cartpole", "--render", str(tmp_path / "b.gif")], "must end in .mp4"),
        (["run", "cartpole", "--render", str(tmp_path / "missing" / "b.mp4")], "does not exist"),
        (["run", "--render", str(tmp_path / "b.mp4")], "explicit MODEL"),
    ]:
        res = CliRunner().invoke(cli, args)
        assert res.exit_code == 2 and message in res.output, (args, res.output)
        assert "Traceback" not in res.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.mp4"]


def test_a_missing_moviepy_is_named_with_the_extra_to_install(monkeypatch):
    real_import = builtins.__import__

    def no_moviepy(name, *args, **kwargs):
        if name == "moviepy" or name.startswith("moviepy."):
            raise ImportError("No module named 'moviepy'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_moviepy)
    with pytest.raises(VideoUnavailable, match=r"dsqn-sdk\[video\]"):
        check_video_support("CartPole-v0")


def test_an_unknown_task_is_refused_before_running():
    with pytest.raises(VideoUnavailable, match="NoSuchTask-v9"):
        check_video_support("NoSuchTask-v9")


def test_the_ffmpeg_binary_reads_the_video(tmp_path):
    """The file is a real H.264/MP4 that ffmpeg decodes, not just a non-empty file."""
    import imageio_ffmpeg

    video = tmp_path / "v.mp4"
    run_model("acrobot", "emulator", episodes=1, seed=0, render=video)
    probe = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-v", "error", "-i", str(video), "-f", "null", "-"],
                           capture_output=True, text=True, timeout=120)
    assert probe.returncode == 0 and probe.stderr == ""
