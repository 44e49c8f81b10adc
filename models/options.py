"""Options declared once, as fields of frozen dataclasses, for every caller that needs them.

An option is a dataclass field with a scalar type (``int``, ``float``, ``str``, ``bool``, a
``Path``, a ``StrEnum`` of modes, a tuple of numbers, each optionally ``| None``), a default,
bounds where it has them (``Annotated[int, Bounds(ge=16, le=512)]``) and its help text: the
docstring under the field, as the house style writes every config field. From that one
declaration ``option_fields`` gives the CLI its flags (``service.cli``), the service its form and
JSON schema, ``GET /methods`` each method's option schema and ``POST /jobs/{id}/restart`` its
body (``service.schemas``); ``check_options`` validates an instance built by a library caller
with the same bounds and modes the schema states.

A field that is not a caller's option (a derived value, a nested config, a reference mesh) is
left out by its type, or explicitly with ``field(metadata=INTERNAL)``; one that only the command
line offers (a torch device, chosen by the worker in the service) with ``metadata=CLI_ONLY``.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import itertools
import textwrap
import types
import typing
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any, Union

from models.errors import InvalidInput
from models.modes import checked

#: field metadata: not an option (set by the pipeline or a library caller)
INTERNAL = {"option": False}
#: field metadata: an option of the command line only, not of the service
CLI_ONLY = {"service": False}


@dataclass(frozen=True)
class Bounds:
    """Inclusive (``ge``, ``le``) or exclusive (``gt``) limits of a numeric option."""

    ge: float | None = None
    le: float | None = None
    gt: float | None = None

    def describe(self) -> str:
        """The limits as a help text writes them: ``16-512``, ``>= 4``, ``> 0``."""
        if self.ge is not None and self.le is not None:
            return f"{_number(self.ge)}-{_number(self.le)}"
        return self.requirement()

    def requirement(self) -> str:
        """The limits as an error message states them: ``in [16, 512]``, ``>= 4``, ``> 0``."""
        if self.ge is not None and self.le is not None:
            return f"in [{_number(self.ge)}, {_number(self.le)}]"
        parts = [
            f">= {_number(self.ge)}" if self.ge is not None else "",
            f"> {_number(self.gt)}" if self.gt is not None else "",
            f"<= {_number(self.le)}" if self.le is not None else "",
        ]
        return " and ".join(p for p in parts if p)

    def admits(self, value: float) -> bool:
        """Whether ``value`` lies within these limits."""
        return (
            (self.ge is None or value >= self.ge)
            and (self.le is None or value <= self.le)
            and (self.gt is None or value > self.gt)
        )


@dataclass(frozen=True)
class Vector:
    """A vector option: how many numbers it takes (one of ``counts``), written ``"x,y,z"``."""

    counts: tuple[int, ...]


@dataclass(frozen=True)
class OptionField:
    """One option as every generator reads it."""

    name: str
    kind: type
    """``int``, ``float``, ``str``, ``bool``, ``Path``, a ``StrEnum`` subclass, or ``tuple`` (numbers)"""
    default: Any
    help: str
    """the docstring under the field, whitespace collapsed"""
    nullable: bool = False
    """None is a valid value (the declared type is ``X | None``)"""
    bounds: Bounds | None = None
    vector: Vector | None = None
    element: type | None = None
    """the numbers' type (``int`` or ``float``) of a ``tuple`` option"""
    service: bool = True
    """offered by the service's form and schema, not only by the command line"""
    owner: str = ""
    """the dataclass that declares it"""

    @property
    def choices(self) -> tuple[str, ...]:
        """The values of a mode option (a ``StrEnum``); empty for any other option."""
        if isinstance(self.kind, type) and issubclass(self.kind, StrEnum):
            return tuple(m.value for m in self.kind)
        return ()

    def describe(self) -> str:
        """The help text with its choices or limits, as a flag's or a form field's description."""
        extra = " | ".join(self.choices) if self.choices else ""
        if self.bounds is not None:
            extra = self.bounds.describe()
        text = self.help.replace("``", "")
        return f"{text} ({extra})" if extra else text


def _number(value: float) -> str:
    return str(int(value)) if float(value).is_integer() else str(value)


def field_docs(cls: type) -> dict[str, str]:
    """Field name -> the docstring written under it, over ``cls`` and its dataclass bases (a
    subclass's own docstring wins).
    """
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if dataclasses.is_dataclass(klass):
            docs.update(_own_field_docs(klass))
    return docs


_FIELD_DOCS: dict[type, dict[str, str]] = {}


def _own_field_docs(cls: type) -> dict[str, str]:
    if cls not in _FIELD_DOCS:
        _FIELD_DOCS[cls] = _parsed_field_docs(cls)
    return _FIELD_DOCS[cls]


def _parsed_field_docs(cls: type) -> dict[str, str]:
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
    docs = {}
    for statement, following in itertools.pairwise(body):
        if (
            isinstance(statement, ast.AnnAssign)
            and isinstance(statement.target, ast.Name)
            and isinstance(following, ast.Expr)
            and isinstance(following.value, ast.Constant)
            and isinstance(following.value.value, str)
        ):
            docs[statement.target.id] = " ".join(following.value.value.split())
    return docs


def _unwrap(annotation: Any) -> tuple[Any, bool, list]:
    """``Annotated[X | None, extras]`` -> (X, nullable, extras)."""
    extras: list = []
    if typing.get_origin(annotation) is typing.Annotated:
        annotation, *extras = typing.get_args(annotation)
    nullable = False
    if typing.get_origin(annotation) in (Union, types.UnionType):
        members = [a for a in typing.get_args(annotation) if a is not type(None)]
        nullable = len(members) < len(typing.get_args(annotation))
        annotation = members[0] if len(members) == 1 else annotation
    if typing.get_origin(annotation) is typing.Annotated:
        annotation, *more = typing.get_args(annotation)
        extras += more
    return annotation, nullable, extras


def _option_kind(annotation: Any) -> tuple[type, type | None] | None:
    """(kind, element type of a tuple) of an option's annotation; None: not an option."""
    if annotation in (int, float, str, bool, Path):
        return annotation, None
    if isinstance(annotation, type) and issubclass(annotation, StrEnum):
        return annotation, None
    if typing.get_origin(annotation) is tuple:
        numbers = set(typing.get_args(annotation)) - {Ellipsis}
        if len(numbers) == 1 and numbers <= {int, float}:
            return tuple, numbers.pop()
    return None


def _evaluated(annotation: Any, owner: type) -> Any:
    """A field's annotation as a type: postponed annotations (strings) are evaluated in the module
    that declares the field, one field at a time, so a name imported only for type checking in a
    field that is not an option never needs to resolve.
    """
    if not isinstance(annotation, str):
        return annotation
    holder = type("_OneField", (), {"__annotations__": {"field": annotation}, "__module__": owner.__module__})
    return typing.get_type_hints(holder, include_extras=True)["field"]


_OPTION_FIELDS: dict[type, tuple[OptionField, ...]] = {}


def option_fields(cls: type) -> tuple[OptionField, ...]:
    """The options ``cls`` (a dataclass) declares, in field order: every field of an option type
    that ``INTERNAL`` does not exclude.
    """
    if cls not in _OPTION_FIELDS:
        _OPTION_FIELDS[cls] = _declared_options(cls)
    return _OPTION_FIELDS[cls]


def _declared_options(cls: type) -> tuple[OptionField, ...]:
    docs = field_docs(cls)
    out = []
    for f in dataclasses.fields(cls):
        if not f.metadata.get("option", True):
            continue
        owner = next(k for k in cls.__mro__ if f.name in getattr(k, "__annotations__", {}))
        annotation, nullable, extras = _unwrap(_evaluated(f.type, owner))
        kinds = _option_kind(annotation)
        if kinds is None:
            continue
        kind, element = kinds
        if f.name not in docs:
            raise TypeError(f"option {cls.__name__}.{f.name} has no docstring under it (its help text)")
        default = f.default if f.default is not dataclasses.MISSING else None
        out.append(
            OptionField(
                name=f.name,
                kind=kind,
                default=default,
                help=docs[f.name],
                nullable=nullable,
                bounds=next((e for e in extras if isinstance(e, Bounds)), None),
                vector=next((e for e in extras if isinstance(e, Vector)), None),
                element=element,
                service=f.metadata.get("service", True),
                owner=owner.__name__,
            )
        )
    return tuple(out)


def option_defaults(cls: type) -> dict[str, Any]:
    """Option name -> default, for the options ``cls`` declares."""
    return {f.name: f.default for f in option_fields(cls)}


def check_value(spec: OptionField, value: Any) -> Any:
    """``value`` checked against ``spec``: a mode's string as its enum member, a number within its
    bounds; ``InvalidInput(invalid_option)`` naming the option otherwise.
    """
    if value is None:
        if spec.nullable:
            return None
        raise _invalid(spec, value, "is required")
    if spec.choices:
        return checked(spec.kind, value, spec.name)
    if spec.kind is bool:
        if not isinstance(value, bool):
            raise _invalid(spec, value, "must be true or false")
        return value
    if spec.kind is str and not isinstance(value, str):
        raise _invalid(spec, value, "must be a string")
    limits = f" {spec.bounds.requirement()}" if spec.bounds is not None else ""
    if spec.kind is int and (isinstance(value, bool) or not isinstance(value, int)):
        raise _invalid(spec, value, f"must be an integer{limits}")
    if spec.kind is float and (isinstance(value, bool) or not isinstance(value, int | float)):
        raise _invalid(spec, value, f"must be a number{limits}")
    if spec.bounds is not None and spec.kind in (int, float) and not spec.bounds.admits(value):
        raise _invalid(spec, value, f"must be{limits}")
    return value


def _invalid(spec: OptionField, value: Any, reason: str) -> InvalidInput:
    return InvalidInput(
        f"{spec.name} {reason}, got {value!r}", code="invalid_option", details={"field": spec.name}
    )


def check_options(instance: Any) -> None:
    """Validate every option of a frozen dataclass ``instance`` (``check_value``), storing a mode
    given as a string as its enum member; call it from ``__post_init__``.
    """
    for spec in option_fields(type(instance)):
        value = check_value(spec, getattr(instance, spec.name))
        if value is not getattr(instance, spec.name):
            object.__setattr__(instance, spec.name, value)
