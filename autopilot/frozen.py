"""Faster construction of the small frozen value objects built every control period.

A frozen dataclass's generated ``__init__`` stores each field with
``object.__setattr__(self, name, value)`` (its own ``__setattr__`` refuses), the generic
attribute path: about half of the cost of building a :class:`autopilot.types.ControlOutput`.
For a class with ``__slots__`` the same store is the slot's descriptor,
``Class.field.__set__(self, value)``, which :func:`fast_init` calls directly. Nothing
else changes: the same parameters, defaults and default factories, ``__post_init__``,
frozen instances, equality, hashing, ``repr`` and :func:`dataclasses.replace`
(tests/test_hot_paths.py).

The coordinated SITL builds about a dozen of these per control period (measurement,
reference, law output, neighbours, the step's output, the plant command): BENCHMARKS.md,
session 5.
"""
from __future__ import annotations

import dataclasses

__all__ = ["fast_init"]


def fast_init(cls: type) -> type:
    """Class decorator (outside ``@dataclass(frozen=True, slots=True)``): the same
    ``__init__``, storing through the slot descriptors.

    Raises
    ------
    TypeError
        For a class that is not a frozen, slotted dataclass, or that has fields this
        does not reproduce (``init=False``, keyword-only, ``InitVar``).
    """
    params = getattr(cls, "__dataclass_params__", None)
    if params is None or not params.frozen or "__slots__" not in cls.__dict__:
        raise TypeError(f"fast_init: {cls.__name__} is not a frozen dataclass with slots")
    fields = dataclasses.fields(cls)
    if any(not f.init or f.kw_only for f in fields) or \
            len(fields) != len(cls.__dataclass_fields__):
        raise TypeError(f"fast_init: {cls.__name__} has fields fast_init does not reproduce")
    ns: dict = {"_MISSING": getattr(dataclasses, "_HAS_DEFAULT_FACTORY", dataclasses.MISSING)}
    args, body = [], []
    for k, f in enumerate(fields):
        ns[f"_set{k}"] = cls.__dict__[f.name].__set__
        if f.default is not dataclasses.MISSING:
            ns[f"_dflt{k}"] = f.default
            args.append(f"{f.name}=_dflt{k}")
            body.append(f"    _set{k}(self, {f.name})")
        elif f.default_factory is not dataclasses.MISSING:
            ns[f"_fact{k}"] = f.default_factory
            args.append(f"{f.name}=_MISSING")
            body.append(f"    _set{k}(self, _fact{k}() if {f.name} is _MISSING else {f.name})")
        else:
            args.append(f.name)
            body.append(f"    _set{k}(self, {f.name})")
    if hasattr(cls, "__post_init__"):
        body.append("    self.__post_init__()")
    src = f"def __init__(self, {', '.join(args)}):\n" + ("\n".join(body) or "    pass") + "\n"
    exec(src, ns)  # noqa: S102 - generated from the class's own fields, as dataclasses does
    init = ns["__init__"]
    init.__qualname__ = f"{cls.__qualname__}.__init__"
    init.__module__ = cls.__module__
    init.__doc__ = cls.__init__.__doc__
    cls.__init__ = init
    return cls
