"""Command-line flags generated from option declarations (``models.options``): the ``c2r3d``
command's and the training commands' flags are the dataclass fields themselves, with the field's
docstring as help, its default and its limits.

Only command-line entry points import this module (it imports typer).
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Iterable, Mapping
from typing import Annotated, Any

import typer

from models.options import OptionField, option_fields


def typer_parameter(option: OptionField, panel: str | None = None) -> inspect.Parameter:
    """A keyword parameter typer reads as ``--option-name``: a boolean is a switch (``--x/--no-x``
    when it defaults to true); a mode, a vector and a tuple of numbers are strings (``auto``,
    ``x,y,z``) checked where they are used, so that a wrong value is the project's one-line
    ``invalid_option`` error naming the valid ones, not typer's usage box.
    """
    name = option.name.replace("_", "-")
    default = option.default
    if option.choices:
        default = default.value
    elif option.kind is tuple and default is not None:
        default = ",".join(map(str, default))
    if option.kind is bool:
        annotation: Any = bool
        flags = (f"--{name}/--no-{name}",) if default else (f"--{name}",)
    else:
        if option.kind is tuple or option.choices:
            annotation = str
        else:
            annotation = option.kind
        if default is None:
            annotation = annotation | None
        flags = (f"--{name}",)
    info = typer.Option(*flags, help=option.describe(), rich_help_panel=panel)
    return inspect.Parameter(
        option.name, inspect.Parameter.KEYWORD_ONLY, default=default, annotation=Annotated[annotation, info]
    )


def parsed(option: OptionField, value: Any) -> Any:
    """A flag's value as the option's type: ``"5500,7200"`` -> ``(5500, 7200)`` for a tuple of
    numbers (a scene vector stays a string, for ``models.scene.options.parse_vector``).
    """
    if option.kind is tuple and option.vector is None and isinstance(value, str):
        element = option.element or float
        return tuple(element(part) for part in value.split(",") if part.strip())
    return value


def with_option_flags(command: Callable, groups: Mapping[str, Iterable[OptionField]]) -> Callable:
    """``command`` (its last parameter ``**options``) with that parameter replaced, for typer, by
    one flag per option of ``groups`` (help panel -> options); typer then passes each flag's
    value to ``command`` by the option's name.
    """
    parameters = inspect.signature(command, eval_str=True).parameters.values()
    fixed = [p for p in parameters if p.kind is not p.VAR_KEYWORD]
    generated = [typer_parameter(option, panel) for panel, group in groups.items() for option in group]
    command.__signature__ = inspect.Signature([*fixed, *generated], return_annotation=None)  # type: ignore[attr-defined]
    return command


def config_values(config: type, values: Mapping[str, Any]) -> dict[str, Any]:
    """The flags' ``values`` of ``config``'s options, parsed (``parsed``), ready for ``config(**...)``."""
    return {o.name: parsed(o, values[o.name]) for o in option_fields(config) if o.name in values}


def config_command(config: type, run: Callable[[Any], object], doc: str) -> Callable:
    """A typer command with one flag per option of the dataclass ``config``, that builds the
    ``config`` from them and calls ``run`` with it (``typer.run(config_command(...))``).
    """

    def command(**options: Any) -> None:
        run(config(**config_values(config, options)))

    command.__doc__ = doc
    return with_option_flags(command, {"Options": option_fields(config)})
