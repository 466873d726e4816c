"""Exceptions that mean "the user asked for something wrong" (exit code 2, no traceback)."""


class EgoframeError(Exception):
    """Base class of every error egoframe reports to a user as one clear message."""


class ConfigError(EgoframeError):
    """A scenario or plugin configuration is invalid. ``problems`` lists every problem found."""

    def __init__(self, message: str, problems: list[str] | None = None):
        super().__init__(message)
        self.problems = list(problems or [message])


class PluginError(EgoframeError):
    """A plugin is unknown, broken, or two plugins claim the same name."""


class ArtifactError(EgoframeError):
    """An artifact (dataset, checkpoint, …) is missing, corrupt or from an incompatible version."""
