"""What identifies a component's *code* in stage keys (see :mod:`egoframe.pipeline`, "Plugin code").

A stage key covers, for every component that the stage's read sections name, the
:func:`component_identity` of the component:

* ``distribution`` and ``version``: the installed distribution that registered it (from the
  entry point's metadata, as ``egoframe plugins`` lists it);
* ``source``: a sha256 over the module files of the component's *package* — every ``*.py``
  under the folder of the top-level package of its factory (and of its config class, when
  that lives in another package), found without importing anything — or ``None`` when the
  version alone identifies the code.

The source is hashed for

* egoframe's **built-in plugins** (the ``egoframe`` distribution's entry points): their
  version is egoframe's, which does not change when their code does;
* third-party code installed **from a local folder** — an editable install (``pip install -e``)
  or ``pip install ./folder`` (both record a ``direct_url.json``) — or not installed at all
  (a source tree on ``sys.path``; a component registered with
  :meth:`~egoframe.registry.Registry.register_module`): such code changes without its
  version changing;
* any distribution whose metadata does not list the component's module file (legacy
  editable installs).

A release installed from a package index (its ``RECORD`` lists the module file and it has no
``direct_url.json``) is identified by its name and version: a new release is a new version.

The core package ``egoframe`` itself is never hashed: its code is identified by
``egoframe.__version__`` and the pipeline's ``ARTIFACT_VERSION`` (hashing it would
invalidate every cache on every commit of the core). Files a plugin reads at run time
(data files, meshes) are not followed; configuration fields naming input files are hashed
by content separately (``egoframe.pipeline.FILE_FIELDS``), and the dart simulator carries its
URDF's meshes into the keys itself (``DartConfig.urdf_files_digest``).

Cost: the first identity of a package reads and hashes its files; later calls in the same
process only ``stat`` them (a file whose size and modification time are unchanged keeps its
digest), so an edited file is noticed even within one process. Measured figures:
``benchmarks/bench_stage_keys.py`` and the ``egoframe.pipeline`` docstring.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import sys
from functools import lru_cache
from importlib import metadata
from pathlib import Path
from typing import Any

#: the core package: identified by its version, never by a hash of its source
CORE_PACKAGE = "egoframe"
BUILTIN_DISTRIBUTION = "egoframe"

# path → (size, mtime_ns, sha256) of module files already hashed in this process
_FILE_DIGESTS: dict[str, tuple[int, int, str]] = {}


def module_of(ref: Any) -> str | None:
    """The module name of a ``"module:attr"`` reference or of an object (its ``__module__``)."""
    if ref is None:
        return None
    if isinstance(ref, str):
        return ref.partition(":")[0] or None
    mod = getattr(ref, "__module__", None)
    return mod if isinstance(mod, str) else None


def package_files(top: str) -> tuple[Path, list[Path]] | None:
    """(root, module files) of the top-level package or module ``top``, located without
    importing it; None when it cannot be found (a builtin, a frozen or a zip-imported module)."""
    roots: list[Path] = []
    single: Path | None = None
    mod = sys.modules.get(top)
    if mod is not None:
        paths = list(getattr(mod, "__path__", None) or [])
        if paths:
            roots = [Path(p) for p in paths]
        elif isinstance(getattr(mod, "__file__", None), str):
            single = Path(mod.__file__)
    else:
        try:
            spec = importlib.util.find_spec(top)
        except (ImportError, ValueError):
            spec = None
        if spec is None:
            return None
        if spec.submodule_search_locations:
            roots = [Path(p) for p in spec.submodule_search_locations]
        elif spec.origin and spec.has_location:
            single = Path(spec.origin)
    if single is not None:
        return (single.parent, [single]) if single.suffix == ".py" and single.is_file() else None
    files: list[Path] = []
    for root in roots:
        if not root.is_dir():
            continue
        for dirpath, dirnames, filenames in os.walk(root):
            dirnames[:] = sorted(d for d in dirnames if d != "__pycache__" and not d.startswith("."))
            files += [Path(dirpath) / f for f in sorted(filenames) if f.endswith(".py")]
    return (roots[0], files) if roots and files else None


def _file_digest(path: Path) -> str:
    st = path.stat()
    key = str(path)
    hit = _FILE_DIGESTS.get(key)
    if hit is not None and hit[0] == st.st_size and hit[1] == st.st_mtime_ns:
        return hit[2]
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    _FILE_DIGESTS[key] = (st.st_size, st.st_mtime_ns, digest)
    return digest


def source_digest(top: str) -> str | None:
    """sha256 over the module files of the top-level package ``top`` (relative path and
    content of each); None when it has none that can be read."""
    found = package_files(top)
    if found is None:
        return None
    root, files = found
    h = hashlib.sha256()
    for f in files:
        try:
            rel = f.relative_to(root).as_posix()
        except ValueError:
            rel = f.name
        try:
            digest = _file_digest(f)
        except OSError:
            continue
        h.update(f"{rel}\0{digest}\n".encode())
    return h.hexdigest()


@lru_cache(maxsize=256)
def _release_files(distribution: str, version: str) -> frozenset[str] | None:
    """Absolute paths of the files an index-installed release lists in its RECORD; None
    when the distribution is unknown, was installed from a local folder or a URL
    (``direct_url.json``), or lists no files."""
    try:
        dist = metadata.distribution(distribution)
    except (metadata.PackageNotFoundError, ValueError):
        return None
    if dist.version != version:
        return None
    try:
        if dist.read_text("direct_url.json"):
            return None
    except (OSError, ValueError):
        return None
    listed = dist.files
    if not listed:
        return None
    out = set()
    for f in listed:
        try:
            out.add(str(Path(dist.locate_file(f)).resolve()))
        except (OSError, ValueError):
            continue
    return frozenset(out)


def _module_file(module: str) -> str | None:
    mod = sys.modules.get(module)
    path = getattr(mod, "__file__", None) if mod is not None else None
    if path is None:
        try:
            spec = importlib.util.find_spec(module) if "." not in module else None
        except (ImportError, ValueError):
            spec = None
        path = spec.origin if spec is not None and spec.has_location else None
        if path is None and "." in module:  # a submodule: find it under its top-level package without importing
            found = package_files(module.split(".")[0])
            if found is not None:
                root, files = found
                rel = Path(*module.split(".")[1:])
                for cand in (root / rel.with_suffix(".py"), root / rel / "__init__.py"):
                    if cand in files:
                        path = str(cand)
                        break
    return str(Path(path).resolve()) if path else None


def needs_source_hash(distribution: str, version: str, modules: list[str]) -> bool:
    """True unless the code is a release installed from an index (module docstring)."""
    if distribution == BUILTIN_DISTRIBUTION:
        return True
    released = _release_files(distribution, version)
    if released is None:
        return True
    for m in modules:
        f = _module_file(m)
        if f is None or f not in released:
            return True
    return False


def component_identity(distribution: str, version: str, factory: Any, config: Any) -> dict[str, Any]:
    """The code identity of one registered component (module docstring)."""
    modules = [m for m in (module_of(factory), module_of(config)) if m]
    tops = sorted({m.split(".")[0] for m in modules} - {CORE_PACKAGE})
    out: dict[str, Any] = {"distribution": distribution, "version": version}
    if tops and needs_source_hash(distribution, version, [m for m in modules if m.split(".")[0] != CORE_PACKAGE]):
        digests = {t: source_digest(t) for t in tops}
        out["source"] = hashlib.sha256(json.dumps(digests, sort_keys=True).encode()).hexdigest()[:16]
    else:
        out["source"] = None
    return out


def clear_caches() -> None:
    """Forget every digest computed in this process (tests)."""
    _FILE_DIGESTS.clear()
    _release_files.cache_clear()
