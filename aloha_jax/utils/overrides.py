"""One parser for "key=value;key=value" overrides of a config (env configs, the chunk-label
heuristic): each value is cast to the type of the default it replaces, so a typo fails here,
with the valid keys, instead of deep inside a jitted function."""

from __future__ import annotations

import ast
import re


def parse(defaults, text: str, what: str) -> dict:
    """defaults: a mapping (ConfigDict or dict) of the valid keys and their default values;
    text: "key=value;key=value" (',' also separates, except inside brackets); what: named in
    the errors. -> {key: value cast to type(defaults[key])}; unknown keys or values of the wrong
    type raise ValueError."""
    out = {}
    for item in filter(None, (t.strip() for t in re.split(r"[;,](?![^()\[\]]*[)\]])", text))):
        if "=" not in item:
            raise ValueError(f"bad override {item!r} for {what}: expected key=value")
        key, value = (t.strip() for t in item.split("=", 1))
        if key not in defaults:
            raise ValueError(f"unknown config key {key!r} for {what}; valid keys: {sorted(defaults.keys())}")
        out[key] = _cast(value, defaults[key], f"{what} config key {key!r}")
    return out


def _cast(value: str, default, what: str):
    kind = type(default)
    try:
        if kind is bool:
            if value.lower() not in ("1", "0", "true", "false"):
                raise ValueError
            return value.lower() in ("1", "true")
        if kind in (tuple, list):
            parsed = ast.literal_eval(value)
            return kind(parsed if isinstance(parsed, (tuple, list)) else (parsed,))
        if kind is str:
            return value
        return kind(value)
    except (ValueError, SyntaxError, TypeError):
        raise ValueError(f"bad value {value!r} for {what} ({kind.__name__})") from None
