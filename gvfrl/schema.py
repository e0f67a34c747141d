"""Hydra schemas generated from the dataclasses they configure (one copy of every default)."""

from __future__ import annotations

import collections.abc
import dataclasses
import typing
from dataclasses import field

__all__ = ["section_schema"]


def section_schema(name: str, trainer_config: type, exclude: tuple[str, ...] = ("seed",),
                   renamed: dict | None = None, extra: typing.Sequence[tuple] = (), module: str | None = None,
                   doc: str | None = None) -> type:
    """A Hydra schema with the fields and defaults of ``trainer_config`` (minus ``exclude``).

    ``extra``: ``(name, type, default)`` fields the schema has before the dataclass's (e.g. a
    switch); ``module``, ``doc``: the schema's ``__module__`` and docstring.

    Sequence-typed fields become lists (OmegaConf stores lists); every other field keeps its
    declared type. Built from the trainer's dataclass, so the two cannot drift apart. Each
    key of ``renamed`` (an earlier name) is an unset placeholder, so that setting it reaches
    the config builder, whose error names the new key (instead of Hydra's "not in schema").
    """
    hints = typing.get_type_hints(trainer_config)
    fields = [(n, t, field(default=d)) for n, t, d in extra]
    for f in dataclasses.fields(trainer_config):
        if f.name in exclude:
            continue
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        declared = hints[f.name]
        origin = typing.get_origin(declared) or declared
        if isinstance(default, (tuple, list)) or origin in (list, tuple, collections.abc.Sequence):
            fields.append((f.name, list, field(default_factory=lambda d=tuple(default): list(d))))
        else:
            fields.append((f.name, declared, field(default=default)))
    for old in renamed or {}:
        fields.append((old, typing.Optional[typing.Any], field(default=None)))
    schema = dataclasses.make_dataclass(name, fields)
    schema.__module__ = module or __name__
    schema.__doc__ = doc or f"The ``{trainer_config.__name__}`` fields as a Hydra section (see the module doc)."
    return schema
