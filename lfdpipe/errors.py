"""The one error hierarchy of lfdpipe: everything the CLI reports as one line, exit 1."""

__all__ = [
    "LfdError",
    "InputError",
    "SchemaError",
    "ConfigError",
    "ArtefactError",
    "ObservationError",
]


class LfdError(Exception):
    """Base of every error lfdpipe raises on purpose.

    The CLI prints ``str(error)`` as one line on stderr and exits with code 1, so the
    message must name the file, topic, row or key involved and what was expected.
    """


class InputError(LfdError):
    """A raw log or table cannot be read or does not hold what was expected."""


class SchemaError(LfdError):
    """A table's columns, types or schema version are not those of its contract."""


class ConfigError(LfdError):
    """A config file has an unknown key, a wrong type or an out-of-range value."""


class ArtefactError(LfdError):
    """A model artefact is missing, tampered with, or of an unsupported version."""


class ObservationError(LfdError):
    """An observation handed to a policy lacks a field, is not finite, or has another layout."""
