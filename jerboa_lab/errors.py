"""Typed errors. Library code raises these; only the CLI turns them into one-line messages.

Like python-can, each error also inherits the matching built-in so callers can catch either.
"""

from __future__ import annotations


class JerboaError(Exception):
    """Base of every error Jerboa Lab raises on purpose."""


class ProfileError(JerboaError, ValueError):
    """A profile (DBC or calibration TOML) is missing, malformed or inconsistent.

    The message always names the file, the key (when there is one) and the problem.
    """

    def __init__(self, path: object, problem: str, key: str | None = None, fix: str | None = None):
        self.path = str(path)
        self.key = key
        self.problem = problem
        self.fix = fix
        where = f"{self.path}: {key}: " if key else f"{self.path}: "
        msg = where + problem + (f" ({fix})" if fix else "")
        super().__init__(msg)


class InputFormatError(JerboaError, ValueError):
    """An input file cannot be read as the format its suffix or contents claim."""


class TruncatedFileError(InputFormatError):
    """A file ended early; ``recovered`` says how much was read before the damage."""

    def __init__(self, msg: str, recovered: object = None):
        super().__init__(msg)
        self.recovered = recovered


class SourceError(JerboaError, OSError):
    """A live source (CAN interface, socket) could not be opened or failed while running."""


class SafetyError(JerboaError, PermissionError):
    """A command that could move a motor was refused (no token, not armed, bad value...)."""


class ConfigError(JerboaError, ValueError):
    """A command-line option or mapping file has an invalid value."""


class OutputExistsError(JerboaError, FileExistsError):
    """An output file or folder exists and the caller did not allow replacing it."""

    def __init__(self, path: object, fix: str = "choose another name or allow overwriting"):
        self.path = str(path)
        super().__init__(f"{self.path} exists; {fix}")


class PreconditionError(JerboaError, ValueError):
    """An estimate cannot hold on this data: ``figure`` measured ``value``, outside ``limit``.

    The message says what is wrong, names the figure that failed with its value and limit, and
    what to change.
    """

    def __init__(self, msg: str, figure: str, value: float, limit: str):
        self.figure = figure
        self.value = value
        self.limit = limit
        super().__init__(msg)


class NoMatchingFramesError(JerboaError, ValueError):
    """A log holds no frame of the robot profile's messages: a wrong bus, or a wrong profile.

    ``seen`` is the log's most frequent ``(arbitration ID, frames)``, ``expected`` the profile's
    ``(message, ID)`` that carry what the analysis needs; the message names both.
    """

    def __init__(
        self,
        msg: str,
        seen: tuple[tuple[int, int], ...] = (),
        expected: tuple[tuple[str, int], ...] = (),
    ):
        self.seen = tuple(seen)
        self.expected = tuple(expected)
        super().__init__(msg)


class MissingQuantityError(NoMatchingFramesError):
    """Frames of the profile arrived, but a quantity the analysis needs never did
    (``missing``: telemetry column names, e.g. ``z_m`` when no boom frame arrived)."""

    def __init__(
        self,
        msg: str,
        missing: tuple[str, ...],
        seen: tuple[tuple[int, int], ...] = (),
        expected: tuple[tuple[str, int], ...] = (),
    ):
        self.missing = tuple(missing)
        super().__init__(msg, seen, expected)
