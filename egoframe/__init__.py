"""egoframe: egocentric visual self-modelling for legged robots, as a plugin framework.

The core defines the interfaces (:mod:`egoframe.interfaces`), the shared records
(:mod:`egoframe.records`), the plugin registry (:mod:`egoframe.registry`), the scenario
loader (:mod:`egoframe.scenario`), the pipeline and the CLI. Every concrete component,
even the built-in ones, is a plugin registered through the ``egoframe`` entry-point group.
"""

from importlib.metadata import PackageNotFoundError, version as _version

import pluggy

try:
    __version__ = _version("egoframe")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

#: Marker for plugin hook implementations: ``@egoframe.hookimpl``.
hookimpl = pluggy.HookimplMarker("egoframe")

#: Version of the hook API (see :mod:`egoframe.hookspecs`). A plugin may declare the
#: version it was written for; a mismatch produces a warning before anything breaks.
HOOK_API_VERSION = 1

__all__ = ["__version__", "hookimpl", "HOOK_API_VERSION"]
