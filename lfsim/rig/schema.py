"""A small JSON-schema checker for ``rig.json`` (the subset :file:`folder.schema.json` uses).

Supported keywords: ``type``, ``properties``, ``required``, ``additionalProperties``,
``items``, ``minItems``, ``maxItems``, ``enum``, ``minimum``, ``exclusiveMinimum``,
``maximum``, ``minLength``, ``anyOf``, ``$ref`` (``#/definitions/...``).  The first violation
becomes a one-line :class:`~lfsim.errors.LfsimError` naming the JSON path.
"""

from __future__ import annotations

import json
import math
import os

from ..errors import LfsimError

#: the description of a rig folder, the file this schema checks
SPEC_FILE = "rig.json"
SCHEMA_PATH = os.path.join(os.path.dirname(__file__), "folder.schema.json")

_TYPES = {
    "object": lambda x: isinstance(x, dict),
    "array": lambda x: isinstance(x, list),
    "string": lambda x: isinstance(x, str),
    "number": lambda x: not isinstance(x, bool) and ((isinstance(x, int) and abs(x) < 2**53)
                                                     or (isinstance(x, float) and math.isfinite(x))),
    "integer": lambda x: ((isinstance(x, int) and not isinstance(x, bool)) or (isinstance(x, float) and x.is_integer()))
    and abs(x) < 2**53,
    "boolean": lambda x: isinstance(x, bool),
    "null": lambda x: x is None,
}


def load_schema() -> dict:
    with open(SCHEMA_PATH) as f:
        return json.load(f)


def _resolve(node: dict, root: dict) -> dict:
    while "$ref" in node:
        ref = node["$ref"]
        if not ref.startswith("#/"):
            raise LfsimError(f"schema: unsupported reference {ref!r}")
        target = root
        for part in ref[2:].split("/"):
            target = target[part]
        node = target
    return node


def _fmt(path: str) -> str:
    return path or "(top level)"


def _check(x, node: dict, root: dict, path: str) -> str | None:
    """Return the first violation as text, or None."""
    node = _resolve(node, root)
    if "anyOf" in node:
        errs = [_check(x, sub, root, path) for sub in node["anyOf"]]
        if all(errs):
            descr = node.get("description") or " or ".join(_resolve(s, root).get("title", "?") for s in node["anyOf"])
            # name the violation of the alternative the entry evidently meant: the one whose required
            # keys it has (a training entry with "lightfield" is an import, not a scan with "frames")
            meant = [e for sub, e in zip(node["anyOf"], errs) if isinstance(x, dict)
                     and _resolve(sub, root).get("required") and all(k in x for k in _resolve(sub, root)["required"])]
            return f"{_fmt(path)}: expected {descr} ({(meant or errs)[0].split(': ', 1)[-1]})"
    t = node.get("type")
    if t is not None:
        ts = t if isinstance(t, list) else [t]
        if not any(_TYPES[k](x) for k in ts):
            return f"{_fmt(path)}: expected {' or '.join(ts)}, got {json.dumps(x)[:40]}"
    if "enum" in node and x not in node["enum"]:
        return f"{_fmt(path)}: {json.dumps(x)} is not one of {', '.join(json.dumps(e) for e in node['enum'])}"
    if _TYPES["number"](x):
        if "minimum" in node and x < node["minimum"]:
            return f"{_fmt(path)}: {x} is below the minimum {node['minimum']}"
        if "exclusiveMinimum" in node and x <= node["exclusiveMinimum"]:
            return f"{_fmt(path)}: {x} must be greater than {node['exclusiveMinimum']}"
        if "maximum" in node and x > node["maximum"]:
            return f"{_fmt(path)}: {x} is above the maximum {node['maximum']}"
    if isinstance(x, str) and "minLength" in node and len(x) < node["minLength"]:
        return f"{_fmt(path)}: empty string"
    if isinstance(x, list):
        if "minItems" in node and len(x) < node["minItems"]:
            return f"{_fmt(path)}: needs at least {node['minItems']} item(s), has {len(x)}"
        if "maxItems" in node and len(x) > node["maxItems"]:
            return f"{_fmt(path)}: at most {node['maxItems']} item(s), has {len(x)}"
        if "items" in node:
            for i, item in enumerate(x):
                e = _check(item, node["items"], root, f"{path}[{i}]")
                if e:
                    return e
    if isinstance(x, dict):
        for key in node.get("required", []):
            if key not in x:
                return f"{_fmt(path)}: missing required key {key!r}"
        props = node.get("properties", {})
        extra = node.get("additionalProperties", True)
        for key, val in x.items():
            sub = f"{path}.{key}" if path else key
            if key in props:
                e = _check(val, props[key], root, sub)
            elif extra is False:
                e = f"{sub}: unknown key (known: {', '.join(sorted(props))})"
            elif isinstance(extra, dict):
                e = _check(val, extra, root, sub)
            else:
                e = None
            if e:
                return e
    return None


def validate(spec, where: str = SPEC_FILE, schema: dict | None = None) -> None:
    """Raise :class:`LfsimError` at the first place ``spec`` violates the folder schema."""
    schema = schema or load_schema()
    e = _check(spec, schema, schema, "")
    if e:
        raise LfsimError(f"{where}: {e}")
