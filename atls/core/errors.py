"""The errors a user can cause, and the exit status the command gives each.

Every error here carries a one-line message that says where the problem is
(the file and the key of a config, the argument of a command, the actuator of
a model); the command prints it as ``atls: error: <message>`` without a
traceback.  Anything else that escapes is a bug.

=====  ==========================================================
 exit  meaning
=====  ==========================================================
  0    success
  1    refused to overwrite an earlier run's outputs (:class:`OutputExists`)
  2    a bad config, model or command-line argument
       (:class:`ConfigError`, :class:`ModelError`, :class:`UsageError`)
  3    the work ran, but some runs failed (their rows say why)
  4    the outputs could not be written (:class:`WriteError`: disk full, no permission)
 130   interrupted (Ctrl-C or SIGTERM); nothing half-written is left
=====  ==========================================================
"""

from __future__ import annotations

from pathlib import Path

__all__ = [
    "AtlsError", "ConfigError", "ModelError", "UsageError", "OutputExists", "WriteError",
    "EXIT_OK", "EXIT_EXISTS", "EXIT_CONFIG", "EXIT_RUNS_FAILED", "EXIT_WRITE", "EXIT_INTERRUPTED",
    "EXIT_STATUSES", "last_line", "AtlsWarning", "GainWarning", "ParamError",
]

EXIT_OK = 0
EXIT_EXISTS = 1
EXIT_CONFIG = 2
EXIT_RUNS_FAILED = 3
EXIT_WRITE = 4
EXIT_INTERRUPTED = 130

EXIT_STATUSES: tuple[tuple[int, str], ...] = (
    (EXIT_OK, "success"),
    (EXIT_EXISTS, "refused to overwrite an earlier run's outputs (give --force, --resume or --out)"),
    (EXIT_CONFIG, "bad config, model or argument (the message names the file and key)"),
    (EXIT_RUNS_FAILED, "some runs failed (their rows and summary say why; the other outputs are written)"),
    (EXIT_WRITE, "the outputs could not be written (the message names the file)"),
    (EXIT_INTERRUPTED, "interrupted (Ctrl-C or SIGTERM)"),
)
"""The exit statuses of the ``atls`` command, as ``atls --help`` lists them."""


class AtlsError(Exception):
    """Base of the errors a user can cause; ``exit_status`` is what the command returns."""

    exit_status = EXIT_CONFIG


class ConfigError(AtlsError, ValueError):
    """A config problem, located by file and key: ``paper.toml: path.x_end: must be > path.x_start``."""

    def __init__(self, file: Path | str, key: str, message: str) -> None:
        self.file, self.key, self.message = str(file), key, message
        super().__init__(f"{file}: {key}: {message}" if key else f"{file}: {message}")


class ModelError(ConfigError):
    """A robot model that cannot be simulated or that the two simulators read differently."""


class UsageError(ConfigError):
    """A bad command-line argument (``file`` is the command, ``key`` the option)."""


class OutputExists(AtlsError, FileExistsError):
    """The output folder holds an earlier run's files and ``force`` was not given."""

    exit_status = EXIT_EXISTS


class WriteError(AtlsError, OSError):
    """An output file could not be written (disk full, no permission); names the file."""

    exit_status = EXIT_WRITE

    def __init__(self, file: Path | str, reason: str) -> None:
        self.file, self.reason = str(file), reason
        super().__init__(f"{file}: cannot write: {reason}")


class ParamError(ValueError):
    """A path or time-law constructor's complaint about one of its parameters: ``param`` is the
    parameter's name (the key under ``[path]`` or ``[timelaw]``), ``message`` what is wrong."""

    def __init__(self, param: str, message: str) -> None:
        super().__init__(f"{param}: {message}")
        self.param, self.message = param, message


class AtlsWarning(UserWarning):
    """Something a user should know that does not stop the work (the command prints it as one
    line ``atls: warning: ...`` on stderr)."""


class GainWarning(AtlsWarning):
    """Controller gains that make the sampled computed-torque loop unstable or badly damped."""


def last_line(exc: BaseException) -> str:
    """The last non-empty line of an exception's text (library errors can span several)."""
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    return lines[-1] if lines else type(exc).__name__
