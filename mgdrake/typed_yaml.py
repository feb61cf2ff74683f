"""One parser for mgdrake's typed YAML configs and records.

Drake's ``yaml_load_typed`` raises ``RuntimeError`` for unknown fields, ``ValueError`` or
``TypeError`` for values of the wrong type, and PyYAML errors for bad syntax. Every
``from_yaml`` in mgdrake turns all of them into the module's own ``MgdrakeError`` with the
same wording, so a user's bad file gives one clear line instead of a traceback;
``ReadConfigFile`` does the same for a file that cannot be read at all. YAML reads ``.nan``
and ``.inf`` as numbers; ``NonFiniteProblem`` finds them in a loaded record, so a file with one
is refused at load rather than deep inside a simulation or an optimisation.
"""

import dataclasses
import math
from pathlib import Path
from typing import Any, TypeVar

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
        error: the text is not valid YAML, does not match the schema, or holds NaN or an
            infinity.
    """
    try:
        loaded = yaml_load_typed(schema=schema, data=text)
    except YAML_ERRORS as e:
        raise error(f"invalid {what} YAML: {e}") from e
    problem = NonFiniteProblem(loaded)
    if problem:
        raise error(f"invalid {what} YAML: {problem}")
    return loaded


def _NonFinitePlaces(value: Any, where: str) -> list[str]:
    """``where``-rooted names of the NaN or infinite numbers in ``value``."""
    if isinstance(value, float):
        return [] if math.isfinite(value) else [f"{where} is {value}"]
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return [place for f in dataclasses.fields(value)
                for place in _NonFinitePlaces(getattr(value, f.name),
                                              f"{where}.{f.name}" if where else f.name)]
    if isinstance(value, (list, tuple)):
        return [place for i, item in enumerate(value)
                for place in _NonFinitePlaces(item, f"{where}[{i}]")]
    if isinstance(value, dict):
        return [place for key, item in value.items()
                for place in _NonFinitePlaces(item, f"{where}.{key}" if where else str(key))]
    return []


def NonFiniteProblem(value: Any, *, where: str = "") -> str | None:
    """What is wrong with a loaded record that holds NaN or an infinity, or None.

    Args:
        value: a dataclass (or a list or dict of them) as ``yaml_load_typed`` built it.
        where: the name of ``value`` in the message ("" for its fields alone).

    Returns:
        For example "objects[0].translation[2] is nan: every number must be finite", naming
        the first few places; None when every number is finite.
    """
    places = _NonFinitePlaces(value, where)
    if not places:
        return None
    more = f" and {len(places) - 3} more" if len(places) > 3 else ""
    return f"{', '.join(places[:3])}{more}: every number must be finite"
