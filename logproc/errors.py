"""The error tree: one root, one subclass per subsystem.

The CLI turns any :class:`LogprocError` into one line (``logproc: error: <file>: <problem>``)
and exit code 1. Raise with ``raise SubsystemError(...) from err`` so ``--debug`` shows the cause.
"""

from __future__ import annotations

from pathlib import Path


class LogprocError(Exception):
    """Root of every error logproc raises on purpose.

    ``path`` names the file the problem is in (when there is one); ``hint`` says how to fix it.
    """

    def __init__(self, message: str, *, path: str | Path | None = None, hint: str | None = None):
        super().__init__(message)
        self.message = message
        self.path = None if path is None else str(path)
        self.hint = hint

    def one_line(self) -> str:
        """The message the CLI prints: file, problem and hint on one line."""
        text = f"{self.path}: {self.message}" if self.path else self.message
        if self.hint:
            text += f" ({self.hint})"
        return " ".join(text.split())


class RecordingError(LogprocError):
    """A recording cannot be opened, decoded, or does not hold what was asked for."""


class WriterError(LogprocError):
    """An output file cannot be written."""


class RecipeError(LogprocError):
    """A recipe or configuration is invalid (unknown key, wrong type, bad value)."""


class GeometryError(LogprocError):
    """Invalid poses, cameras or transforms (e.g. a zero-norm quaternion)."""


class FeatureError(LogprocError):
    """Feature extraction or matching failed, or a weight package is missing."""


class MapError(LogprocError):
    """A map cannot be built, loaded, or does not match the query."""


class LocalizationError(LogprocError):
    """Localization cannot run (not: a frame failed to localize, which is a result)."""


class EvalError(LogprocError):
    """Estimates and ground truth cannot be associated or scored."""


class EnhanceError(LogprocError):
    """The image enhancer cannot be trained, loaded or applied."""


class SynthError(LogprocError):
    """The simulator was given an impossible configuration."""


class VizError(LogprocError):
    """The Rerun viewer or an .rrd file cannot be written."""


class BatchError(LogprocError):
    """A campaign file is invalid or the executor is unavailable."""
