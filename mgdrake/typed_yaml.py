"""One parser for mgdrake's typed YAML configs and records.

Drake's ``yaml_load_typed`` raises ``RuntimeError`` for unknown fields, ``ValueError`` or
``TypeError`` for values of the wrong type, and PyYAML errors for bad syntax. Every
``from_yaml`` in mgdrake turns all of them into the module's own ``MgdrakeError`` with the
same wording, so a user's bad file gives one clear line instead of a traceback;
``ReadConfigFile`` does the same for a file that cannot be read at all.
"""

from pathlib import Path
from typing import TypeVar

import yaml
from pydrake.common.yaml import yaml_load_typed

from mgdrake.errors import MgdrakeError

T = TypeVar("T")

YAML_ERRORS = (RuntimeError, ValueError, TypeError, yaml.YAMLError)


class ConfigFileError(MgdrakeError, OSError):
    """A configuration file named by the user is missing or unreadable."""


def ReadConfigFile(path: Path) -> str:
    """The text of a configuration file named on a command line (``--config FILE``).

    Raises:
        ConfigFileError: it is missing or unreadable.
    """
    try:
        return Path(path).read_text()
    except OSError as e:
        raise ConfigFileError(f"cannot read the configuration file {path}: "
                              f"{e.strerror or e}") from e


def LoadTypedYaml(schema: type[T], text: str, *, error: type[MgdrakeError], what: str) -> T:
    """Parses ``text`` into a ``schema`` dataclass (``yaml_load_typed``).

    Args:
        schema: the dataclass type.
        text: YAML text.
        error: raised on failure.
        what: names the kind of file in the message ("invalid {what} YAML: ...").

    Raises:
        error: the text is not valid YAML or does not match the schema.
    """
    try:
        return yaml_load_typed(schema=schema, data=text)
    except YAML_ERRORS as e:
        raise error(f"invalid {what} YAML: {e}") from e
