"""What a URDF file declares, read without dartpy: joints, links, the mesh files it names.

Used three times: by :meth:`DartConfig.scenario_checks <egoframe_dart.config.DartConfig.scenario_checks>`
(``egoframe validate`` names a missing mesh, a wrong joint or link name, a neutral stance
outside a joint's limits, a link mass or inertia DART cannot simulate before anything runs),
by the robot loader (effort limits, package folders for DART's resolver, the same mass
checks) and by :func:`urdf_files_digest`, which puts the content of the URDF and of every
mesh file it names into the stage keys (``DartConfig.urdf_files_digest``).

Paths. ``urdf`` may be a file path (``~`` expanded, relative to the working directory) or
``python://<package>/<path inside it>``, a file shipped inside an installed Python package
(``python://pybullet_data/a1/a1.urdf``). Mesh names inside the URDF may be relative to the
URDF's folder, absolute, ``file://`` URIs or ROS-style ``package://<name>/<path>``, where
``<name>`` is looked up as a folder named so in the URDF's folder or any folder above it
(the layout of a ROS package checkout), and else as the URDF's own folder.
"""

from __future__ import annotations

import hashlib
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
class InertialInfo:
    """A link's ``<inertial>`` as written: each value is the attribute's text (None: absent)."""

    mass: str | None
    #: ixx, iyy, izz, ixy, ixz, iyz → text; None when the ``<inertia>`` element is absent
    inertia: dict[str, str | None] | None


@attrs.frozen
class UrdfInfo:
    path: Path
    joints: dict[str, JointInfo]
    links: tuple[str, ...]
    meshes: tuple[MeshRef, ...]
    #: package:// names → the folders they resolve to
    packages: dict[str, Path]
    #: link → its ``<inertial>`` (links without one are absent: DART gives them 1 kg, unit inertia)
    inertials: dict[str, InertialInfo] = attrs.field(factory=dict)

    @property
    def movable_joints(self) -> list[str]:
        return [n for n, j in self.joints.items() if j.movable]

    @property
    def collision_meshes(self) -> list[MeshRef]:
        return [m for m in self.meshes if m.role == "collision"]

    def missing_meshes(self) -> list[MeshRef]:
        return [m for m in self.meshes if m.path is None or not m.path.is_file()]

    def inertia_problems(self) -> list[str]:
        """What DART cannot simulate in the links' masses and inertias, one line per kind of
        problem (each naming the file, the links and the values); empty when all is well.

        * everywhere: a ``<mass>`` or an ``<inertia>`` value that is not a finite number, a
          negative mass, a negative ``ixx``/``iyy``/``izz`` (DART's URDF parser turns a value
          it cannot read into a massless or inertia-less body and goes on);
        * a mass of exactly 0 only where the link moves as a body of its own: a massless frame
          (an ``imu_link``, a foot marker) fixed by ``fixed`` joints to a link with mass moves
          with it and is fine; a link that nothing with mass is fixed to — on a revolute,
          prismatic, continuous, floating or planar joint, or the root — would be a massless
          moving body (DART warns "can cause ... segfault"; its joints freeze or the physics
          blows up). A zero moment of inertia on a link with mass is accepted: such URDFs
          (pybullet_data's ``laikago.urdf``) simulate.
        """
        name = self.path.name
        bad: dict[str, list[str]] = {}
        zero: dict[str, list[str]] = {}  # link → its zero values, as written
        full: set[str] = set()
        for link in self.links:
            inertial = self.inertials.get(link)
            if inertial is None:
                full.add(link)  # DART's default body: 1 kg, unit inertia
                continue
            values = _inertial_values(inertial)
            problems = [f"{k} is missing" if text is None else f"{k} {text!r} is not a finite number"
                        for k, (text, v) in values.items() if v is None]
            m = values["mass"][1]
            if m is not None and m < 0:
                problems.append(f"mass {values['mass'][0]!r} is negative")
            problems += [f"{k} {values[k][0]!r} is negative" for k in _DIAGONAL if values[k][1] is not None and values[k][1] < 0]
            if problems:
                bad[link] = problems
                continue
            zeros = [f"mass {values['mass'][0]}"] if values["mass"][1] == 0 else []  # a zero inertia alone runs (pybullet's laikago)
            if zeros:
                zero[link] = zeros
            else:
                full.add(link)
        out = []
        if bad:
            shown = "; ".join(f"link '{link}': {', '.join(p)}" for link, p in list(bad.items())[:4])
            more = f" (and {len(bad) - 4} more links)" if len(bad) > 4 else ""
            out.append(f"{name}: {shown}{more}: DART cannot simulate these; give each <inertial> a <mass value> that is a "
                       "finite number >= 0 (kg) and an <inertia> with finite ixx, iyy, izz >= 0 and ixy, ixz, iyz (kg·m²)")
        moving = [link for link in zero if not (self._welded(link) & full)]
        if moving:
            shown = ", ".join(f"'{link}' ({self._how_attached(link)}; {', '.join(zero[link])})" for link in moving[:4])
            more = f" and {len(moving) - 4} more" if len(moving) > 4 else ""
            out.append(f"{name}: links that move as bodies of their own have a zero mass: {shown}{more}; DART cannot simulate "
                       "a massless moving body: give each a positive mass, or attach it by a fixed joint to a link that has one")
        return out

    def _welded(self, link: str) -> set[str]:
        """The links that move as one rigid body with ``link`` (joined through fixed joints, which
        DART loads as weld joints)."""
        group, todo = {link}, [link]
        while todo:
            here = todo.pop()
            for j in self.joints.values():
                if j.type != "fixed":
                    continue
                other = j.child if j.parent == here else j.parent if j.child == here else None
                if other is not None and other not in group:
                    group.add(other)
                    todo.append(other)
        return group

    def _how_attached(self, link: str) -> str:
        j = next((j for j in self.joints.values() if j.child == link), None)
        return "the root link" if j is None else f"{j.type} joint '{j.name}'"


def _float(text: str | None, default: float) -> float:
    if text is None:
        return default
    try:
        v = float(text)
    except ValueError:
        return default
    return v if math.isfinite(v) else default


_DIAGONAL = ("ixx", "iyy", "izz")
_INERTIA_KEYS = ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")


def _strict_float(text: str | None) -> float | None:
    """The number ``text`` spells, as URDF parsers read it (no surrounding blanks), or None
    when it is absent, not a number, NaN or infinite."""
    if text is None:
        return None
    text = text.strip()
    try:
        v = float(text)
    except ValueError:
        return None
    return v if math.isfinite(v) else None


def _inertial_values(inertial: InertialInfo) -> dict[str, tuple[str | None, float | None]]:
    """key → (text as written, its finite value or None) for the mass and the six moments
    (an absent ``<inertia>`` reads as zero moments: what DART then simulates)."""
    out = {"mass": (inertial.mass, _strict_float(inertial.mass))}
    for k in _INERTIA_KEYS:
        text = "0" if inertial.inertia is None else inertial.inertia.get(k)
        out[k] = (text, _strict_float(text))
    return out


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
    inertials: dict[str, InertialInfo] = {}
    for link in root.findall("link"):
        inertial = link.find("inertial")
        if inertial is not None:
            mass, inertia = inertial.find("mass"), inertial.find("inertia")
            inertials[link.get("name", "")] = InertialInfo(
                None if mass is None else mass.get("value"),
                None if inertia is None else {k: inertia.get(k) for k in _INERTIA_KEYS})
        for role in ("collision", "visual"):
            for element in link.findall(role):
                for mesh in element.iter("mesh"):
                    fn = mesh.get("filename", "")
                    meshes.append(MeshRef(link.get("name", ""), role, fn, _resolve_mesh(fn, path.parent, packages) if fn else None))
    return UrdfInfo(path, joints, links, tuple(meshes), packages, inertials)


#: (URDF path, size, mtime, inode) → the mesh file names it writes and where they resolve to
_REFERENCES: dict[tuple, tuple[tuple[str, str], ...]] = {}


def urdf_files_digest(urdf: str) -> str | None:
    """``sha256:<hex>`` over the content of the URDF file that ``urdf`` names and of every mesh
    file it names (collision and visual, resolved as the loader resolves them: relative to the
    URDF's folder, ``package://``, ``file://``), each under its name as written in the URDF (so
    the digest does not depend on where a project is checked out); a missing mesh enters as
    missing (``egoframe validate`` reports it). None when the URDF cannot be found or read.

    Cheap to repeat: the URDF is parsed once per (path, size, mtime), and each file's content
    hash is memoised per (path, size, mtime, inode) by :func:`egoframe.artifacts.file_digest`
    (the hash an image texture's ``path`` gets), so a preset's megabytes of meshes are hashed
    once per process and only ``stat``-ed after that."""
    from egoframe.artifacts import file_digest

    try:
        p = resolve_urdf(urdf)
        st = p.stat()
    except (ConfigError, OSError):
        return None
    key = (str(p.resolve()), st.st_size, st.st_mtime_ns, st.st_ino)
    refs = _REFERENCES.get(key)
    if refs is None:
        try:
            info = read_urdf(p)
        except ConfigError:
            return None
        refs = tuple(sorted({(m.filename, str(m.path) if m.path is not None else "") for m in info.meshes}))
        if len(_REFERENCES) >= 64:
            _REFERENCES.pop(next(iter(_REFERENCES)))
        _REFERENCES[key] = refs
    h = hashlib.sha256(file_digest(p).encode())
    for filename, resolved in refs:
        digest = file_digest(resolved) if resolved else "unresolved"
        if digest.startswith("missing:"):
            digest = "missing"  # the name as written is hashed, not where it was looked for
        h.update(f"\0{filename}\0{digest}".encode())
    return "sha256:" + h.hexdigest()
