"""A real (metadata-only) plugin distribution written into a folder, for tests of how egoframe
finds and loads third-party plugins through their ``egoframe`` entry point."""

from __future__ import annotations

import textwrap
from pathlib import Path


def make_distribution(root: Path, pkg: str, files: dict[str, str], version: str = "0.3.0") -> Path:
    """Package ``pkg`` (``files``: name → source, ``{pkg}`` replaced) and its dist-info under
    ``root``, whose ``egoframe`` entry point is ``pkg.plugin``; returns ``root``."""
    (root / pkg).mkdir(parents=True)
    (root / pkg / "__init__.py").write_text("")
    for name, text in files.items():
        (root / pkg / name).write_text(textwrap.dedent(text).replace("{pkg}", pkg))
    info = root / f"{pkg}-{version}.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {pkg}\nVersion: {version}\n")
    (info / "entry_points.txt").write_text(f"[egoframe]\n{pkg} = {pkg}.plugin\n")
    return root
