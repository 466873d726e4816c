"""What a URDF file declares, read without dartpy: joints, links, the mesh files it names.

Used twice: by :meth:`DartConfig.scenario_checks <egoframe_dart.config.DartConfig.scenario_checks>`
(``egoframe validate`` names a missing mesh, a wrong joint or link name, a neutral stance
outside a joint's limits before anything runs) and by the robot loader (effort limits,
package folders for DART's resolver).

Paths. ``urdf`` may be a file path (``~`` expanded, relative to the working directory) or
``python://<package>/<path inside it>``, a file shipped inside an installed Python package
(``python://pybullet_data/a1/a1.urdf``). Mesh names inside the URDF may be relative to the
URDF's folder, absolute, ``file://`` URIs or ROS-style ``package://<name>/<path>``, where
``<name>`` is looked up as a folder named so in the URDF's folder or any folder above it
(the layout of a ROS package checkout), and else as the URDF's own folder.
"""

from __future__ import annotations

import importlib.util
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import attrs

from egoframe.errors import ConfigError

SCHEME = "python://"
#: a URDF is XML text naming its meshes: anything larger is not one (and would be parsed whole)
MAX_URDF_BYTES = 64 << 20
#: the optional extra that installs ``pybullet_data`` (the robot presets' URDFs)
ROBOTS_EXTRA = "pip install -e '.[robots]'  (or: pip install pybullet)"


def resolve_urdf(path: str) -> Path:
    """The file a ``urdf`` setting names (see the module docstring); raises ConfigError
    naming the setting when a ``python://`` package is not installed."""
    if path.startswith(SCHEME):
        rest = path[len(SCHEME):]
        package, _, inner = rest.partition("/")
        if not package or not inner:
            raise ConfigError(f"urdf: {path!r}: write python://<package>/<path inside the package>")
        try:
            spec = importlib.util.find_spec(package)
        except (ImportError, ValueError):
            spec = None
        if spec is None or not spec.submodule_search_locations:
            hint = f"; it comes with the robots extra: {ROBOTS_EXTRA}" if package == "pybullet_data" else ""
            raise ConfigError(f"urdf: {path!r}: the Python package '{package}' is not installed{hint}")
        return Path(next(iter(spec.submodule_search_locations))) / inner
    return Path(path).expanduser()


@attrs.frozen
class JointInfo:
    name: str
    type: str  # revolute, continuous, prismatic, fixed, floating, planar
    parent: str
    child: str
    lower: float  # -inf when the URDF gives none (continuous joints)
    upper: float
    effort: float | None  # N·m; None when the URDF gives none (or 0)

    @property
    def movable(self) -> bool:
        return self.type in ("revolute", "continuous", "prismatic")


@attrs.frozen
class MeshRef:
    link: str
    role: str  # "collision" or "visual"
    filename: str  # as written in the URDF
    path: Path | None  # where it resolves to (None: a package:// name found nowhere)


@attrs.frozen
class UrdfInfo:
    path: Path
    joints: dict[str, JointInfo]
    links: tuple[str, ...]
    meshes: tuple[MeshRef, ...]
    #: package:// names → the folders they resolve to
    packages: dict[str, Path]

    @property
    def movable_joints(self) -> list[str]:
        return [n for n, j in self.joints.items() if j.movable]

    @property
    def collision_meshes(self) -> list[MeshRef]:
        return [m for m in self.meshes if m.role == "collision"]

    def missing_meshes(self) -> list[MeshRef]:
        return [m for m in self.meshes if m.path is None or not m.path.is_file()]


def _float(text: str | None, default: float) -> float:
    if text is None:
        return default
    try:
        v = float(text)
    except ValueError:
        return default
    return v if math.isfinite(v) else default


def _package_folder(name: str, urdf_dir: Path) -> Path:
    for folder in (urdf_dir, *urdf_dir.parents):
        if folder.name == name:
            return folder
        if (folder / name).is_dir():
            return folder / name
    return urdf_dir


def _resolve_mesh(filename: str, urdf_dir: Path, packages: dict[str, Path]) -> Path | None:
    if filename.startswith("package://"):
        name, _, rest = filename[len("package://"):].partition("/")
        folder = packages.setdefault(name, _package_folder(name, urdf_dir))
        return folder / rest
    if filename.startswith("file://"):
        return Path(filename[len("file://"):])
    p = Path(filename)
    return p if p.is_absolute() else urdf_dir / p


def read_urdf(path: Path) -> UrdfInfo:
    """Parse ``path``; ConfigError naming the file when it is missing or not URDF XML."""
    if not path.is_file():
        raise ConfigError(f"urdf: file not found: {path}")
    size = path.stat().st_size
    if size > MAX_URDF_BYTES:
        raise ConfigError(f"urdf: {path} is {size / 2**20:.0f} MiB; a URDF larger than {MAX_URDF_BYTES >> 20} MiB is refused "
                          "(meshes belong in their own files)")
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"urdf: {path} is not readable URDF XML: {exc}") from None
    if root.tag != "robot":
        raise ConfigError(f"urdf: {path}: the root element is <{root.tag}>, not <robot>")
    joints: dict[str, JointInfo] = {}
    for j in root.iter("joint"):
        name, kind = j.get("name"), j.get("type")
        parent, child = j.find("parent"), j.find("child")
        if not name or kind is None or parent is None or child is None:
            continue  # e.g. <transmission><joint name=...> entries
        lim = j.find("limit")
        lower = _float(lim.get("lower") if lim is not None else None, -math.inf)
        upper = _float(lim.get("upper") if lim is not None else None, math.inf)
        if kind == "continuous":
            lower, upper = -math.inf, math.inf
        effort = _float(lim.get("effort") if lim is not None else None, 0.0)
        joints[name] = JointInfo(name, kind, parent.get("link", ""), child.get("link", ""), lower, upper, effort if effort > 0 else None)
    links = tuple(x.get("name", "") for x in root.findall("link"))
    packages: dict[str, Path] = {}
    meshes = []
    for link in root.findall("link"):
        for role in ("collision", "visual"):
            for element in link.findall(role):
                for mesh in element.iter("mesh"):
                    fn = mesh.get("filename", "")
                    meshes.append(MeshRef(link.get("name", ""), role, fn, _resolve_mesh(fn, path.parent, packages) if fn else None))
    return UrdfInfo(path, joints, links, tuple(meshes), packages)
