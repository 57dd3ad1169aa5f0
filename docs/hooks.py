"""mkdocs hook: put the format spec and the project's top-level files into the site as they are.

spec/qsnn-format.md (with its JSON Schema beside it, so the spec's relative link works),
CHANGELOG.md, CONTRIBUTING.md and LICENSE live outside docs/; the build copies them, so the
site never holds a hand-made duplicate.
"""

from __future__ import annotations

from pathlib import Path

from mkdocs.structure.files import File, Files

ROOT = Path(__file__).resolve().parent.parent
COPIED = {
    "spec/qsnn-format.md": "spec/qsnn-format.md",
    "spec/schema/qsnn-metadata.schema.json": "spec/schema/qsnn-metadata.schema.json",
    "changelog.md": "CHANGELOG.md",
    "contributing.md": "CONTRIBUTING.md",
}


def on_files(files: Files, config) -> Files:
    for site_path, source in COPIED.items():
        files.append(File.generated(config, site_path, abs_src_path=str(ROOT / source)))
    license_text = (ROOT / "LICENSE").read_text(encoding="utf-8")
    files.append(File.generated(config, "license.md", content=f"# License\n\n```text\n{license_text}\n```\n"))
    return files
