"""Scene files for the command line: read TOML or JSON, write them back (--dump-config).

A file holds the command's flags by their long names, dashes or underscores alike:
`trees = 30`, `leaf-color = "#55aa33"`, `light = ["10,30,10:0.8"]`.

Imports nothing in app/ (nor anything else of forestcl): the bottom of app/.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

FORMATS = (".toml", ".json")


def load(path, flag: str = "--config") -> dict:
    """The settings in a .toml or .json file, keys with underscores; ValueError naming `flag`
    if unreadable."""
    path = Path(path)
    if path.suffix.lower() not in FORMATS:
        raise ValueError(f"{flag} must be a .toml or .json file, got {str(path)!r}")
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise ValueError(f"{flag}: cannot read {str(path)!r}: {e.strerror or e}") from None
    except UnicodeDecodeError:
        raise ValueError(f"{flag}: {str(path)!r} is not UTF-8 text") from None
    try:
        data = json.loads(text) if path.suffix.lower() == ".json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as e:
        raise ValueError(f"{flag}: {str(path)!r} is not valid {path.suffix[1:].upper()}: {e}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{flag}: {str(path)!r} must hold a table of settings")
    return {str(k).replace("-", "_"): v for k, v in data.items()}


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return json.dumps(str(v))  # a JSON string is a valid TOML basic string


def dumps(settings: dict, fmt: str) -> str:
    """Settings (None values left out) as TOML or JSON text, keys with dashes."""
    items = {k.replace("_", "-"): v for k, v in settings.items() if v is not None}
    if fmt == ".json":
        return json.dumps(items, indent=2) + "\n"
    return "".join(f"{k} = {_toml_value(v)}\n" for k, v in items.items())
