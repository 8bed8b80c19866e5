"""A spec as text: what ``alice-il algos`` prints and the generated params tables read."""

from __future__ import annotations

import ast
import dataclasses
import inspect
import textwrap
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from alice_il.algorithms.api import Spec


def field_docs(cls: type) -> dict[str, str]:
    """The docstring written under each field of a config dataclass (base classes included)."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        except (OSError, TypeError, SyntaxError):
            continue
        body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
        for a, b in zip(body, body[1:]):
            if (isinstance(a, ast.AnnAssign) and isinstance(a.target, ast.Name) and isinstance(b, ast.Expr)
                    and isinstance(b.value, ast.Constant) and isinstance(b.value.value, str)):
                docs[a.target.id] = " ".join(b.value.value.split())
    return docs


def _default_needs(spec: Spec) -> tuple[frozenset[str], str]:
    """What ``spec`` needs at its default params, and a note when params can change that."""
    if spec.needs_for is None:
        return spec.needs, ""
    cls = next(iter(spec.variants.values())) if spec.variants else spec.config
    try:
        return spec.needs_of(cls()), " at the defaults; some params change it"
    except TypeError:  # a config without defaults for every field
        return spec.needs, ""


#: What ``describe`` says of an algorithm whose members train one after another (``Spec.batched`` False).
SEQUENTIAL = "trains its seeds one after another: bench runs each seed as its own job"


def describe(spec: Spec) -> str:
    """A spec as text: name, needs, docstring, whether its seeds train one after another and every
    param with its default and doc."""
    needs, note = _default_needs(spec)
    lines = [f"{spec.name}  (needs: {', '.join(sorted(needs)) or 'nothing'}{note})",
             f"    {spec.doc.splitlines()[0] if spec.doc else ''}"]
    if not spec.batched:
        lines.append(f"    {SEQUENTIAL}")
    for variant, cls in (spec.variants or {"": spec.config}).items():
        docs = field_docs(cls)
        if variant:
            lines.append(f"    variant = {variant!r}:")
        for f in dataclasses.fields(cls):
            if f.name == "bc":
                continue
            default = f.default if f.default is not dataclasses.MISSING else (
                f.default_factory() if f.default_factory is not dataclasses.MISSING else "(required)")
            lines.append(f"      {f.name} = {default!r}: {docs.get(f.name, '')}")
    return "\n".join(lines)
