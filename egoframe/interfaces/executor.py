"""Executor: runs independent jobs (rollouts, collection shards), possibly in parallel.

The failure contract every executor keeps (checked by :func:`egoframe.testing.check_executor`):

* **Deterministic errors are not retried.** An error that would happen again on a second
  attempt — any :class:`egoframe.errors.EgoframeError` (``ConfigError``, ``ArtifactError``,
  ``PluginError``), ``ValueError``, ``TypeError`` and, generally, anything that is not an
  infrastructure failure (see :func:`is_retryable`), and a full disk — ends ``map`` at its
  first occurrence (the other jobs of that ``map`` are stopped or abandoned).
  The parent re-raises **the same exception type** (so a ``ConfigError`` in a worker is still
  a ``ConfigError``, exit status 2 and one message at the command line) with a message that
  starts with the job's :attr:`Job.key` and, where known, the component it was running::

      collect-shard-3 (simulator 'dart'): simulator 'dart' configuration: ...

  The worker's traceback is kept as the exception's ``__cause__``.
* **Infrastructure failures are retried**: a dead worker (``BrokenProcessPool``, Ray's
  worker/node-died errors), ``OSError`` (I/O, connections, timeouts; not ``ENOSPC`` /
  ``EDQUOT``, raised at once with their ``errno``) and ``MemoryError``
  (and the ``OutOfMemoryError`` of torch / Ray). A job is attempted at most
  ``1 + retries`` times; every retry is logged as a warning on the ``egoframe.executor``
  logger; when the attempts run out, ``map`` raises ``RuntimeError("<key> failed after N
  attempt(s): ...")`` chained to the last error.
* **Exceptions cross process boundaries intact.** A worker wraps whatever its job raised in
  a :class:`JobFailure` (always picklable: the original is shipped as pickled bytes only when
  it survives a pickle round trip, else rebuilt in the parent from its type and message), so
  an exception class with an unusual constructor can never break a process pool.

The helpers below implement this for any executor: a worker runs :func:`call_job`; the
parent turns what it caught into the exception to raise with :func:`job_error` and decides
between retry and failure with :attr:`JobFailure.retryable` / :func:`is_retryable`.
"""

from __future__ import annotations

import abc
import builtins
import errno
import importlib
import logging
import pickle
import traceback
from collections.abc import Callable, Sequence
from typing import Any

import attrs

#: Retries are logged (as warnings) on this logger.
log = logging.getLogger("egoframe.executor")


@attrs.frozen
class Job:
    """A picklable unit of work: ``fn(*args)``. ``fn`` must be importable at module level.

    ``key`` labels the job in progress and error messages. ``plugin`` optionally names the
    component the job runs on behalf of (``"simulator 'dart'"``); when it is empty, an error
    message names the component inferred from the failing traceback (see :func:`job_plugin`).
    """

    fn: Callable[..., Any]
    args: tuple = ()
    key: str = ""  # a label used in progress and error messages
    plugin: str = ""  # e.g. "simulator 'dart'"; "" = infer from the traceback


class Executor(abc.ABC):
    """Construct with the plugin's config: ``Executor(config)``.

    ``map`` returns results in job order. A job whose worker dies, or that fails with an
    infrastructure error (:func:`is_retryable`), is retried up to ``retries`` times; results
    of a failed attempt are never used. Jobs must therefore be idempotent (collection shards
    write to a temporary folder and rename it at the end). A job that raises a deterministic
    error is not retried: ``map`` raises that exception type, its message prefixed with the
    job's key and component (see the module documentation).
    """

    name: str = ""
    workers: int = 1
    retries: int = 2

    @abc.abstractmethod
    def map(
        self, jobs: Sequence[Job], progress: Callable[[int, int], None] | None = None
    ) -> list[Any]:
        """Run every job; ``progress(done, total)`` after each completes."""

    def close(self) -> None:  # noqa: B027 - optional
        """Release workers."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# ---------------------------------------------------------------- failure classification
#: Exception types that may succeed on another attempt (checked after :data:`DETERMINISTIC`).
RETRYABLE: tuple[type[BaseException], ...] = (OSError, MemoryError)
#: Class names (anywhere in the MRO) of infrastructure errors of libraries that egoframe does
#: not import to classify: worker deaths of concurrent.futures and Ray, out-of-memory errors.
RETRYABLE_NAMES = frozenset({
    "BrokenProcessPool", "BrokenExecutor",
    "WorkerCrashedError", "LocalRayletDiedError", "NodeDiedError", "RayActorError", "ActorDiedError",
    "ActorUnavailableError", "ObjectLostError", "OwnerDiedError", "ObjectReconstructionFailedError",
    "ObjectFetchTimedOutError", "ReferenceCountingAssertionError", "ObjectStoreFullError",
    "OutOfDiskError", "OutOfMemoryError", "RaySystemError",
})


#: ``OSError`` numbers that another attempt cannot cure (a full disk, an exhausted quota)
PERMANENT_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT})


def _deterministic() -> tuple[type[BaseException], ...]:
    from ..errors import EgoframeError

    return (EgoframeError, ValueError, TypeError)


def is_retryable(exc: BaseException) -> bool:
    """Whether ``exc`` is an infrastructure failure worth another attempt.

    Never for :class:`~egoframe.errors.EgoframeError`, ``ValueError`` or ``TypeError`` (they
    are deterministic even when they also derive from a retryable type); yes for ``OSError``
    (I/O, connections, timeouts) except a full disk or quota (:data:`PERMANENT_ERRNOS`, raised
    at once like a deterministic error), ``MemoryError`` and the worker-died / out-of-memory
    errors named in :data:`RETRYABLE_NAMES`; no for anything else (``RuntimeError``,
    ``KeyError``, ``AssertionError`` …: a bug in job code does not go away on a second attempt).
    """
    if isinstance(exc, JobFailure):
        return exc.retryable
    if isinstance(exc, _deterministic()):
        return False
    if isinstance(exc, OSError) and exc.errno in PERMANENT_ERRNOS:
        return False
    if isinstance(exc, RETRYABLE):
        return True
    return any(c.__name__ in RETRYABLE_NAMES for c in type(exc).__mro__)


# ---------------------------------------------------------------- which component failed
def _ref_of(obj: Any) -> tuple[str, str] | None:
    """``(module, qualname)`` of a ``"module:attr"`` string or an importable object."""
    if isinstance(obj, str):
        module, _, attr = obj.partition(":")
        return (module, attr) if module else None
    module, qual = getattr(obj, "__module__", None), getattr(obj, "__qualname__", None)
    return (module, qual) if isinstance(module, str) and isinstance(qual, str) else None


def _candidates(args: Any, limit: int = 200) -> list[tuple[str, str, str, str]]:
    """Components reachable from a job's arguments: ``(label, module, qualname, obj_id)``.

    Two shapes are recognised: a component *spec* (any object with ``kind``, ``name`` and a
    ``factory`` reference, e.g. :class:`egoframe.world.BuiltSpec`) and a built component (an
    instance of one of the interfaces, its kind taken from :data:`egoframe.interfaces.KINDS`).
    Containers, attrs instances and plain objects are searched a few levels deep.
    """
    from . import KINDS

    found: list[tuple[str, str, str, str]] = []
    seen: set[int] = set()
    stack: list[tuple[Any, int]] = [(args, 0)]
    while stack and len(seen) < limit:
        obj, depth = stack.pop()
        if id(obj) in seen or obj is None or isinstance(obj, (str, bytes, int, float, bool)):
            continue
        seen.add(id(obj))
        kind, name = getattr(obj, "kind", None), getattr(obj, "name", None)
        if isinstance(kind, str) and isinstance(name, str) and kind in KINDS and hasattr(obj, "factory"):
            ref = _ref_of(obj.factory)
            if ref is not None:
                found.append((f"{kind} '{name}'", ref[0], ref[1], ""))
        for k, iface in KINDS.items():
            if isinstance(obj, iface):
                label = f"{k} '{name}'" if isinstance(name, str) and name else f"{k} {type(obj).__qualname__}"
                found.append((label, type(obj).__module__, type(obj).__qualname__, str(id(obj))))
                break
        if depth >= 4:
            continue
        if isinstance(obj, dict):
            children = list(obj.values())
        elif isinstance(obj, (list, tuple, set, frozenset)):
            children = list(obj)
        elif attrs.has(type(obj)):
            children = [getattr(obj, f.name, None) for f in attrs.fields(type(obj))]
        elif hasattr(obj, "__dict__") and not isinstance(obj, type):
            children = list(vars(obj).values())
        else:
            children = []
        stack.extend((c, depth + 1) for c in children[:64])
    return found


def _frames(exc: BaseException) -> list[Any]:
    """The frames of ``exc``'s traceback (and of its causes), innermost first."""
    out: list[Any] = []
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        frames = []
        tb = exc.__traceback__
        while tb is not None:
            frames.append(tb.tb_frame)
            tb = tb.tb_next
        out.extend(reversed(frames))
        exc = exc.__cause__ or exc.__context__
    return out


def job_plugin(exc: BaseException, job: Job) -> str:
    """The component a failure happened in, as ``"kind 'name'"``; ``""`` when unknown.

    ``job.plugin`` when set. Otherwise the components reachable from the job's arguments
    are matched against the failing traceback, innermost frame first: a method of the
    component's class (``self``), then a function in the module of its factory, then — for
    a plugin package other than the core's and the job function's — any module of its
    package. An ambiguous match names nothing rather than the wrong component.
    """
    if job.plugin:
        return job.plugin
    try:
        cands = _candidates(job.args)
        if not cands:
            return ""
        fn_pkg = str(getattr(job.fn, "__module__", "") or "").split(".")[0]
        frames = _frames(exc)

        def unique(labels: list[str]) -> str:
            labels = sorted(set(labels))
            return labels[0] if len(labels) == 1 else ""

        for frame in frames:
            module = frame.f_globals.get("__name__", "")
            this = frame.f_locals.get("self")
            if this is not None:
                t = type(this)
                hit = unique([c[0] for c in cands if (c[1], c[2]) == (t.__module__, t.__qualname__)])
                if hit:
                    return hit
            hit = unique([c[0] for c in cands if c[1] == module])
            if hit:
                return hit
        for frame in frames:
            pkg = str(frame.f_globals.get("__name__", "")).split(".")[0]
            if pkg and pkg not in {"egoframe", fn_pkg}:
                hit = unique([c[0] for c in cands if c[1].split(".")[0] == pkg])
                if hit:
                    return hit
    except Exception:  # noqa: BLE001 - naming the component is best effort, never a new failure
        return ""
    return ""


# ---------------------------------------------------------------- carrying failures home
class RemoteTraceback(Exception):
    """The formatted traceback of a job's exception in its worker (set as ``__cause__``)."""

    def __init__(self, text: str):
        super().__init__(text)
        self.text = text

    def __str__(self) -> str:
        return "\n\n" + self.text.rstrip()


def _class_path(cls: type) -> str:
    return f"{cls.__module__}:{cls.__qualname__}"


class JobFailure(Exception):
    """Picklable carrier of an exception a job raised in a worker process.

    Fields (all plain data): ``payload`` (the pickled original exception, or ``None`` when
    it does not survive a pickle round trip), ``types`` (``"module:qualname"`` of its class
    and base classes), ``message`` (``str`` of it), ``traceback`` (formatted), ``plugin``
    (:func:`job_plugin`) and ``retryable`` (:func:`is_retryable`, decided in the worker, where
    the exception's class is certainly importable).
    """

    def __init__(self, payload: bytes | None, types: list[str], message: str, traceback: str, plugin: str, retryable: bool):
        super().__init__(message)
        self.payload = payload
        self.types = list(types)
        self.message = message
        self.traceback = traceback
        self.plugin = plugin
        self.retryable = bool(retryable)

    def __reduce__(self):
        return (type(self), (self.payload, self.types, self.message, self.traceback, self.plugin, self.retryable))

    def __str__(self) -> str:
        return f"{self.types[0].rpartition(':')[2] if self.types else 'Exception'}: {self.message}"

    @classmethod
    def capture(cls, exc: BaseException, job: Job) -> JobFailure:
        """Wrap ``exc`` (raised by ``job`` in this process) for the trip to the parent."""
        payload: bytes | None
        try:
            payload = pickle.dumps(exc)
            pickle.loads(payload)  # an exception that cannot be rebuilt would break a pool
        except Exception:  # noqa: BLE001
            payload = None
        types = [_class_path(c) for c in type(exc).__mro__ if issubclass(c, BaseException) and c not in (BaseException, object)]
        try:
            message = str(exc)
        except Exception:  # noqa: BLE001
            message = f"<unprintable {type(exc).__name__}>"
        text = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
        return cls(payload, types, message, text, job_plugin(exc, job), is_retryable(exc))

    def rebuild(self) -> BaseException:
        """The original exception: unpickled, else an instance of the nearest importable class
        of its MRO carrying the message (``Exception`` at worst); ``__cause__`` is the worker's
        traceback as a :class:`RemoteTraceback`."""
        exc: BaseException | None = None
        if self.payload is not None:
            try:
                exc = pickle.loads(self.payload)
            except Exception:  # noqa: BLE001 - e.g. the class is not importable here
                exc = None
        if not isinstance(exc, BaseException):
            exc = _instance_of(self.types, self.message)
        exc.__cause__ = RemoteTraceback(self.traceback)
        exc.__suppress_context__ = True
        return exc


def _instance_of(types: list[str], message: str) -> BaseException:
    for path in types:
        module, _, qual = path.partition(":")
        try:
            cls: Any = builtins if module == "builtins" else importlib.import_module(module)
            for part in qual.split("."):
                cls = getattr(cls, part)
        except Exception:  # noqa: BLE001
            continue
        if not (isinstance(cls, type) and issubclass(cls, Exception)):
            continue
        try:
            exc = cls(message)
        except Exception:  # noqa: BLE001 - a constructor with other arguments
            try:
                exc = cls.__new__(cls)
                Exception.__init__(exc, message)
            except Exception:  # noqa: BLE001
                continue
        try:
            text = str(exc)
        except Exception:  # noqa: BLE001 - a __str__ that needs attributes we could not set
            continue
        if text == message or type(exc).__str__ is BaseException.__str__:
            return exc
    return Exception(message)


def call_job(job: Job) -> Any:
    """Run ``job`` in a worker: its result, or a :class:`JobFailure` raised for what it raised."""
    try:
        return job.fn(*job.args)
    except Exception as exc:  # noqa: BLE001 - every failure is carried home and classified there
        raise JobFailure.capture(exc, job) from None


def job_label(job: Job, index: int, plugin: str = "") -> str:
    """``"<key> (<plugin>)"``: how messages name a job (``job #i`` when it has no key)."""
    label = job.key or f"job #{index}"
    return f"{label} ({plugin})" if plugin else label


def job_error(job: Job, index: int, exc: BaseException) -> BaseException:
    """The exception ``map`` raises for a deterministic failure of ``job``.

    ``exc`` is what the parent caught: a :class:`JobFailure` (rebuilt into the original type)
    or the job's own exception (jobs run in this process). Its message is prefixed in place
    with :func:`job_label` (key and component), so ``str(err)`` reads
    ``"collect-shard-3 (simulator 'dart'): <the original message>"``; the type, its other
    attributes (``ConfigError.problems`` …) and the worker traceback (``__cause__``) stay.
    """
    if isinstance(exc, JobFailure):
        plugin = job.plugin or exc.plugin
        err = exc.rebuild()
    else:
        plugin = job_plugin(exc, job)
        err = exc
    prefix = job_label(job, index, plugin) + ": "
    try:
        _prefix_message(err, prefix)
    except Exception:  # noqa: BLE001 - an exception whose message cannot be changed keeps it
        pass
    try:
        err.egoframe_job = job.key or f"#{index}"  # for programs that want the key itself
    except Exception:  # noqa: BLE001
        pass
    return err


def _prefix_message(err: BaseException, prefix: str) -> None:
    """Make ``str(err)`` start with ``prefix`` (a note when its ``__str__`` will not have it)."""
    if isinstance(err, OSError) and err.strerror:  # "[Errno 28] <prefix>No space left ...": errno kept
        if not str(err.strerror).startswith(prefix):
            err.strerror = prefix + str(err.strerror)
        return
    original = str(err)
    if original.startswith(prefix):
        return
    old_args = err.args
    if type(err).__str__ is BaseException.__str__ or (len(old_args) == 1 and isinstance(old_args[0], str)):
        err.args = (prefix + original,)
        if not str(err).startswith(prefix):  # a __str__ of its own (KeyError's repr, ...)
            err.args = old_args
    if not str(err).startswith(prefix):
        err.add_note(prefix.rstrip(": ") + " failed")


def describe_failure(exc: BaseException) -> str:
    """One line for logs: ``"TypeName: message"`` (the original type for a :class:`JobFailure`)."""
    if isinstance(exc, JobFailure):
        return str(exc)
    return "".join(traceback.format_exception_only(type(exc), exc)).strip()
