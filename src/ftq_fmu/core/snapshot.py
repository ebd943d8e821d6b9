"""Plain-data snapshots of the core objects: what a core's ``state()`` returns and ``restore`` checks.

A core's state is **plain data**: ``None``, ``bool``, ``int`` (any size), ``float``, ``str``, and
lists and string-keyed dicts of those.  It holds what evolves as the core steps (a plant's state and
its noise generator, a differentiator's estimates and previous samples, a controller's dynamic
extension), never what is derived from the core's parameters: the core that restores a state is
built from the same parameters first.  Plain data is what a host may store, send and read back
(``json`` writes it exactly: a float by its ``repr``), and reading it constructs no object of the
core's choosing.

``restore(state)`` takes nothing on trust: ``checked`` compares the state with the core's own
current one, field by field (the same keys, the same types, the same list lengths), and raises
``ValueError`` naming the first field that differs; a field of ``optional`` may hold ``None`` or a
float whatever the core holds now (e.g. the previous sample, ``None`` before the first step).

Standard library only, and none of it imported: the core stands alone.
"""

from __future__ import annotations

#: the scalar types of plain data (``None`` besides): a bool is an int, so types are compared exactly
SCALARS = (bool, int, float, str)


def is_plain(value) -> bool:
    """Whether ``value`` is plain data (tuples count as lists)."""
    if value is None or type(value) in SCALARS:
        return True
    if type(value) in (list, tuple):
        return all(is_plain(v) for v in value)
    if type(value) is dict:
        return all(type(k) is str and is_plain(v) for k, v in value.items())
    return False


def plain(value, field: str = "state"):
    """A copy of the plain data ``value`` (tuples become lists), sharing nothing mutable with it.

    Raises ``ValueError`` naming ``field`` (and where below it) if ``value`` is not plain data."""
    if value is None or type(value) in SCALARS:
        return value
    if type(value) in (list, tuple):
        return [plain(v, f"{field}[{i}]") for i, v in enumerate(value)]
    if type(value) is dict:
        out = {}
        for k, v in value.items():
            if type(k) is not str:
                raise ValueError(f"{field}: key {k!r} is not a string")
            out[k] = plain(v, f"{field}.{k}")
        return out
    raise ValueError(f"{field}: {type(value).__name__} is not plain data")


def capture(obj, fields) -> dict:
    """{field: a plain copy of ``obj``'s attribute}: a core's ``state()``."""
    return {f: plain(getattr(obj, f), f) for f in fields}


def _kind(value) -> str:
    return "None" if value is None else type(value).__name__


def conform(value, reference, field: str, optional=frozenset()):
    """``value`` checked against ``reference`` (plain data), returned as a fresh copy.

    The same type as the reference (exactly: a bool is no int, an int no float), the same length
    for a list, the same keys for a dict, recursively; where the key of a dict is in ``optional``,
    ``None`` or a float.  Raises ``ValueError`` naming the field that differs."""
    if reference is None or type(reference) in SCALARS:
        if field.rsplit(".", 1)[-1] in optional:
            if value is None or type(value) is float:
                return value
            raise ValueError(f"field {field!r}: expected a float or None, got {_kind(value)}")
        if type(value) is not type(reference):
            raise ValueError(f"field {field!r}: expected {_kind(reference)}, got {_kind(value)}")
        return value
    if type(reference) in (list, tuple):
        if type(value) is not list:
            raise ValueError(f"field {field!r}: expected a list, got {_kind(value)}")
        if len(value) != len(reference):
            raise ValueError(f"field {field!r}: expected {len(reference)} entries, got {len(value)}")
        return [conform(v, r, f"{field}[{i}]", optional) for i, (v, r) in enumerate(zip(value, reference))]
    if type(reference) is dict:
        return checked(value, reference, field, optional)
    raise ValueError(f"field {field!r}: the reference is not plain data ({_kind(reference)})")


def checked(state, reference: dict, owner: str, optional=frozenset()) -> dict:
    """``state`` checked against ``reference`` (the core's own ``state()``), as a fresh copy.

    ``owner`` names the core in the messages (``Plant``, ``Plant._rng``...); see ``conform``."""
    if type(state) is not dict:
        raise ValueError(f"{owner}: a state is a dict of its fields, got {_kind(state)}")
    missing, extra = sorted(set(reference) - set(state)), sorted(set(state) - set(reference))
    if missing or extra:
        what = "; ".join(filter(None, [missing and f"missing {missing}", extra and f"unknown {extra}"]))
        raise ValueError(f"{owner}: the state's fields differ from the core's ({what})")
    return {k: conform(state[k], reference[k], f"{owner}.{k}", optional) for k in reference}
