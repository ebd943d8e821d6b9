"""Reading the small configuration files of the tools (scenarios, sweeps): TOML or JSON."""

from __future__ import annotations

import json
from pathlib import Path


def load_mapping(path: str | Path) -> dict:
    """The top-level table of a ``.toml`` file, or the object of a JSON file (raises OSError/ValueError)."""
    path = Path(path)
    text = path.read_text()
    if path.suffix == ".toml":
        import tomllib

        return tomllib.loads(text)
    data = json.loads(text)
    if not isinstance(data, dict):
        raise ValueError("the top level must be an object/table")
    return data
