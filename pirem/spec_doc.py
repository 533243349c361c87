"""The spec reference (``docs/spec.md``) generated from the Pydantic models of :mod:`pirem.spec`.

One table per model, reached from :class:`~pirem.spec.ExperimentSpec` through its fields
(alternatives of a union each get their own table): key, type, default and the field's
description.  ``tests/test_docs.py`` checks that ``docs/spec.md`` is this text.
"""
from __future__ import annotations

import types
import typing
from typing import Any, Literal

from pydantic import BaseModel
from pydantic_core import PydanticUndefined

from .spec import ExperimentSpec

HEADER = """# Spec reference

Every key of an experiment YAML file, generated from the field descriptions of
`pirem/spec.py` (regenerate: `python -c "from pirem.spec_doc import spec_reference;
open('docs/spec.md', 'w').write(spec_reference())"`). Unknown keys are errors. A key whose
value is a section is described in that section's own table. A file may also start with
`extends: _base.yaml` and override that base file's keys (docs/usage.md, "Composing specs").
"""


def _models(annotation: Any) -> list[type[BaseModel]]:
    """The Pydantic models an annotation admits (through unions, lists and optionals)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return [m for arg in typing.get_args(annotation) for m in _models(arg)]


def _type_name(annotation: Any) -> str:
    """A short readable name of a field's type."""
    origin = typing.get_origin(annotation)
    if origin is Literal:
        return " \\| ".join(repr(a) if isinstance(a, str) else str(a) for a in typing.get_args(annotation))
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(annotation))
    if origin is list:
        (arg,) = typing.get_args(annotation) or (Any,)
        return f"list of {_type_name(arg)}"
    if annotation is type(None):
        return "null"
    if isinstance(annotation, type):
        return annotation.__name__
    return str(annotation).replace("typing.", "")


def _default(field) -> str:
    if field.default is PydanticUndefined:
        return "list" if field.default_factory is list else ("required" if field.default_factory is None else "")
    if isinstance(field.default, BaseModel):
        return "(section)"
    return f"`{field.default!r}`" if field.default is not None else "`None`"


def _table(model: type[BaseModel], path: str) -> list[str]:
    doc = (model.__doc__ or "").strip().split("\n\n")[0].replace("\n", " ")
    lines = [f"## `{path}` ({model.__name__})", ""]
    if doc and not doc.startswith("Usage docs"):
        lines += [doc, ""]
    lines += ["| key | type | default | meaning |", "|---|---|---|---|"]
    for name, field in model.model_fields.items():
        desc = (field.description or "").replace("|", "\\|").replace("\n", " ")
        lines.append(f"| `{name}` | {_type_name(field.annotation)} | {_default(field)} | {desc} |")
    return lines + [""]


def spec_reference() -> str:
    """The markdown of ``docs/spec.md``: every model reachable from :class:`ExperimentSpec`."""
    out = [HEADER]
    seen: set[type[BaseModel]] = set()
    queue: list[tuple[type[BaseModel], str]] = [(ExperimentSpec, "(top level)")]
    while queue:
        model, path = queue.pop(0)
        if model in seen:
            continue
        seen.add(model)
        out += _table(model, path)
        for name, field in model.model_fields.items():
            sub = f"{name}" if path == "(top level)" else f"{path}.{name}"
            queue += [(m, sub) for m in _models(field.annotation) if m not in seen]
    return "\n".join(out)
