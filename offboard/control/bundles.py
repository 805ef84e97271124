"""Named argument bundles for the compiled kernels, and the flat entry points generated from them.

The kernels take their data as NamedTuples (``EnvelopeState``, ``FilterParams``, ``NetworkArrays`` ...): the order
of every field is written once, in the class, and compiled code reads fields by name. There are two kinds:

* **array bundles**: every field an ndarray. These hold the state the kernels update in place (views of the
  parts' arrays).
* **value bundles**: every field a float, int, bool or tuple of floats. These hold the parameters. Plain values
  cost nothing in compiled code. An array read out of a bundle, or handed to a compiled function, costs an atomic
  incref/decref pair that numba does not prune in kernels of this size (~14 ns a pair, measured).

Across the Python -> numba boundary a NamedTuple is expensive, because numba types it on its slow (Python) path.
Measured with numba 0.68 on the 2-core bench machine: 66 arrays passed flat cost 4.1 us per call to unbox; the same
arrays in 11 NamedTuples cost 11.4 us, and in 11 plain tuples 5.1 us. Per flat argument: ~63 ns for an array,
~15 ns for a float or int, ~38 ns for a bool.

So every kernel that Python calls on the hot path gets a **flat entry point**. It is a compiled wrapper, generated
from the kernel's signature and the bundles' ``_fields``:

* its parameters are the leaves: each array of an array bundle, except that the arrays that are views of one
  buffer (:func:`carve`; a filter's state rows) are passed as that buffer, once; and one float64 array holding
  every value bundle (ints and bools are exact in it). So the SSNN-APPC step takes 12 arrays, not 63 (issue 11:
  unboxing 63 arrays was 4 us of a 13 us step hot, 9-15 us with cold caches);
* its body rebuilds the bundles, with constant offsets (``buffer[a:b]``, reshaped for 2-D fields: views, the same
  memory and the same C-contiguous types as before), and calls the kernel.

An array bundle whose arrays change from call to call (a step's inputs) is named in ``FlatEntry(kernel,
per_call=(...))``: it is not bound, and its fields are the wrapper's parameters right after the leading ones, in
the bundle's field order: the caller passes ``*Bundle(field=..., ...)`` (the NamedTuple keeps the order), or, where
building the tuple each call costs too much, the arrays themselves in that order.

Bundles nest, each kind in its own: an array bundle may hold array bundles and a value bundle value bundles
(the SSNN-APPC step takes ``CascadeState``, the parts' state, and ``CascadeParts``, their parameters). The flat
entry flattens them to the same leaves (a nested array is ``<bundle>__<field>__<field>``; a nested value bundle is
packed in place, depth first) and its body rebuilds the nesting. A per-call bundle is flat. Nesting the cascade's
16 bundles into 2 (and its 10 inputs into ``CascadeInputs``) cost nothing measurable: 15.98 us median against
15.99 before, the two timed in lockstep in one process on one replayed trajectory (docs/results/speed.md, "Kernel
bundles").

``FlatEntry.bind(**bundles)`` takes the bundles by name and checks every type. It returns the wrapper,
specialised for the tuple lengths (which are part of the generated code), with the matching leaves. Each step then
calls ``bound.call(<leading arguments>, *bound.args)``. Both sides come from the same class definitions, so no
second copy of the order has to be kept in step by hand; a bundle in the wrong parameter is a TypeError. A value
bundle is copied at ``bind()`` time, since parameters do not change while a controller runs. What the named form
costs: the SSNN-APPC step went from 12.4 to 13.0 us median (the old positional kernel and this one, interleaved in
one process on the same replayed trajectory). The extra wrapper level is most of it.

The wrapper's source is generated, so numba's disk cache needs a real file to stamp:

* the code object is compiled with the kernel's own file as its file name, so a change there invalidates the cache,
  as it does for the kernel;
* the function is named with a hash of its source, so a change to any bundle gives a new name and a stale cache
  entry is never loaded.

The source is kept in ``Bound.source``. With ``OFFBOARD_NO_JIT=1`` the same wrapper runs uncompiled.
"""

from __future__ import annotations

import hashlib
import inspect
import numbers
import typing
from typing import Any, NamedTuple

import numpy as np

from ..jit import njit

__all__ = ["floats", "is_bundle", "is_value_bundle", "is_array_bundle", "carve", "FlatEntry", "Bound"]

SCALARS = (float, int, bool)


def floats(values) -> tuple[float, ...]:
    """A value bundle's tuple field (``tuple[float, ...]``) from any sequence of numbers."""
    return tuple(float(x) for x in values)


def is_bundle(tp) -> bool:
    """True for a NamedTuple class (a bundle type)."""
    return isinstance(tp, type) and issubclass(tp, tuple) and hasattr(tp, "_fields")


def _hints(tp) -> dict:
    return typing.get_type_hints(tp)


def _is_float_tuple(tp) -> bool:
    return typing.get_origin(tp) is tuple and all(a in (float, Ellipsis) for a in typing.get_args(tp))


def is_value_bundle(tp) -> bool:
    """A bundle whose fields are all floats, ints, bools, tuples of floats or value bundles (nested)."""
    return is_bundle(tp) and all(t in SCALARS or _is_float_tuple(t) or is_value_bundle(t)
                                 for t in _hints(tp).values())


def is_array_bundle(tp) -> bool:
    """A bundle whose fields are all ndarrays or array bundles (nested)."""
    return is_bundle(tp) and all(t is np.ndarray or is_array_bundle(t) for t in _hints(tp).values())


def _check(value, tp) -> None:
    if type(value) is not tp:
        raise TypeError(f"expected a {tp.__name__} bundle, got {type(value).__name__}")


def _pack(value, tp) -> tuple[np.ndarray, tuple]:
    """A value bundle as one float64 array (nested bundles in place, depth first), and its layout: per field None
    for a scalar, the length of a tuple field, or the layout of a nested bundle."""
    _check(value, tp)
    hints, flat, layout = _hints(tp), [], []
    for f, v in zip(tp._fields, value):
        t = hints[f]
        if is_bundle(t):
            packed, sub = _pack(v, t)
            flat += packed.tolist()
            layout.append(sub)
        elif t in SCALARS:
            if not isinstance(v, numbers.Real) or (t is not float and float(int(v)) != v):
                raise TypeError(f"{tp.__name__}.{f} must be a {t.__name__}, got {v!r}")
            flat.append(float(v))
            layout.append(None)
        else:
            if not isinstance(v, tuple):
                raise TypeError(f"{tp.__name__}.{f} must be a tuple of floats, got {type(v).__name__}")
            flat += [float(x) for x in v]
            layout.append(len(v))
    return np.array(flat, dtype=float), tuple(layout)


def _size(layout: tuple) -> int:
    """How many floats a value bundle of ``layout`` packs into."""
    return sum(1 if n is None else n if isinstance(n, int) else _size(n) for n in layout)


def _unpack_expr(name: str, tp, layout: tuple, alias: str, start: int = 0, aliases=None) -> str:
    """The expression rebuilding value bundle ``tp`` from the packed array ``name`` (constant offsets from
    ``start``); a nested bundle class is named ``aliases(cls)`` (default: its class name)."""
    hints, parts, o = _hints(tp), [], start
    alias_of = aliases or (lambda cls: cls.__name__)
    for f, n in zip(tp._fields, layout):
        t = hints[f]
        if isinstance(n, tuple):
            parts.append(_unpack_expr(name, t, n, alias_of(t), o, alias_of))
            o += _size(n)
        elif n is None:
            parts.append({float: f"float({name}[{o}])", int: f"int({name}[{o}])",
                          bool: f"bool({name}[{o}] != 0.0)"}[t])
            o += 1
        else:
            items = "".join(f"float({name}[{o + i}]), " for i in range(n))
            parts.append(f"({items})")
            o += n
    return f"{alias}({', '.join(parts)})"


def carve(fields, dtype=float) -> np.ndarray:
    """Move the arrays named by ``fields`` ((object, attribute) pairs, all of ``dtype``) into one buffer: each
    attribute becomes a view of its own part of the buffer, holding the same values. A kernel's entry point then
    takes the buffer once, not each array (``bind``: one array to unbox per buffer, not one per field)."""
    arrays = [np.asarray(getattr(o, a)) for o, a in fields]
    buf = np.zeros(sum(a.size for a in arrays), dtype=dtype)
    at = 0
    for (o, name), a in zip(fields, arrays):
        view = buf[at:at + a.size].reshape(a.shape)
        view[...] = a
        setattr(o, name, view)
        at += a.size
    return buf


def _home(a: np.ndarray):
    """(buffer, element offset) when ``a`` is a non-empty C-contiguous view inside a C-contiguous array of its
    dtype that owns its memory (a :func:`carve` buffer, a filter's state rows), else None."""
    b = a.base
    if not isinstance(b, np.ndarray) or b.base is not None or not b.flags.c_contiguous \
            or not a.flags.c_contiguous or b.dtype != a.dtype or a.size == 0 or a.ndim == 0:
        return None
    off, rem = divmod(a.__array_interface__["data"][0] - b.__array_interface__["data"][0], a.itemsize)
    if rem or off < 0 or off + a.size > b.size:
        return None
    return b, off


class Bound(NamedTuple):
    """A flat entry point specialised for some bundles: ``call(<leading arguments>, *args)``."""

    call: Any
    args: tuple
    source: str


def _array_spec(value, tp, flat: list, homes: dict) -> tuple:
    """Where each leaf of array bundle ``value`` goes (nested bundles recursively, in field order): None for an
    array passed flat (appended to ``flat``), (buffer number, offset, shape) for a view of a buffer (the buffer
    kept in ``homes``), ("nested", spec) for a nested bundle."""
    _check(value, tp)
    hints, fields = _hints(tp), []
    for f, a in zip(tp._fields, value):
        if is_bundle(hints[f]):
            fields.append(("nested", _array_spec(a, hints[f], flat, homes)))
            continue
        if not isinstance(a, np.ndarray):
            raise TypeError(f"{tp.__name__}.{f} must be an ndarray, got {type(a).__name__}")
        home = _home(a)
        if home is None:
            fields.append(None)
            flat.append(a)
        else:  # a view of a buffer: the buffer is passed (once), the view rebuilt at a constant offset
            k = homes.setdefault(id(home[0]), (len(homes), home[0]))[0]
            fields.append((k, home[1], a.shape))
    return tuple(fields)


def _arrays_expr(prefix: str, tp, fields: tuple, alias_of, flat: list) -> str:
    """The expression rebuilding array bundle ``tp`` of spec ``fields`` (:func:`_array_spec`); the names of the
    arrays passed flat (``<prefix>__<field>``, nested: ``<prefix>__<field>__<field>``) are appended to ``flat``."""
    hints, parts = _hints(tp), []
    for f, home in zip(tp._fields, fields):
        name = f"{prefix}__{f}"
        if home is None:
            flat.append(name)
            parts.append(name)
        elif home[0] == "nested":
            parts.append(_arrays_expr(name, hints[f], home[1], alias_of, flat))
        else:
            k, off, shape = home
            n = int(np.prod(shape))
            parts.append(f"_h{k}[{off}:{off + n}]" + ("" if len(shape) == 1 else f".reshape({shape!r})"))
    return f"{alias_of(tp)}({', '.join(parts)})"


class FlatEntry:
    """The flat, compiled entry points of ``kernel`` (see the module docstring). ``kernel``'s bundle parameters
    must come last; ``bind`` takes all of them, by name, but those named in ``per_call`` (passed at each call).
    A bound bundle may nest bundles of its own kind (arrays in arrays, values in values); a per-call one may not."""

    def __init__(self, kernel, per_call: tuple[str, ...] = ()):
        self.kernel = kernel
        self.py_func = getattr(kernel, "py_func", kernel)
        self.params = list(inspect.signature(self.py_func).parameters)
        hints = typing.get_type_hints(self.py_func)
        self.types = {p: hints.get(p) for p in self.params}
        n_bundles = 0
        for p in reversed(self.params):
            if not is_bundle(self.types[p]):
                break
            n_bundles += 1
        self.leading = self.params[:len(self.params) - n_bundles]
        self.bundle_params = self.params[len(self.leading):]
        for p in self.bundle_params:
            tp = self.types[p]
            if not is_value_bundle(tp) and not is_array_bundle(tp):
                raise TypeError(f"{tp.__name__}: a bundle is either all arrays or all values")
        self.per_call = tuple(per_call)
        for p in self.per_call:
            if p not in self.bundle_params or not all(t is np.ndarray for t in _hints(self.types[p]).values()):
                raise TypeError(f"{self.py_func.__name__}: per_call {p!r} is not a flat array bundle parameter")
        self._compiled: dict = {}

    def bind(self, **bundles) -> Bound:
        bound = [p for p in self.bundle_params if p not in self.per_call]
        if set(bundles) != set(bound):
            raise TypeError(f"{self.py_func.__name__}: bind() takes {bound}, got {sorted(bundles)}")
        flat, homes, values, spec = [], {}, [], []
        for p in self.bundle_params:
            if p in self.per_call:
                spec.append(("per_call",))
                continue
            tp, value = self.types[p], bundles[p]
            if is_value_bundle(tp):
                packed, layout = _pack(value, tp)
                spec.append(("values", sum(v.size for v in values), layout))
                values.append(packed)
            else:
                spec.append(("arrays", _array_spec(value, tp, flat, homes)))
        key = (tuple(spec), len(homes), bool(values))
        if key not in self._compiled:
            self._compiled[key] = self._generate(*key)
        call, source = self._compiled[key]
        buffers = [b.reshape(-1) for _, b in sorted(homes.values(), key=lambda kb: kb[0])]
        packed = [np.concatenate(values)] if values else []
        return Bound(call, tuple(flat + buffers + packed), source)

    def _generate(self, spec: tuple, n_homes: int, has_values: bool):
        """The wrapper's source and its compiled function: parameters ``leading``, the arrays passed flat
        (``<bundle>__<field>``), the buffers ``_h0``, ``_h1`` ... and ``_values`` (every value bundle, packed)."""
        classes: dict = {}

        def alias_of(tp) -> str:
            return classes.setdefault(tp, f"_B{len(classes)}_{tp.__name__}")

        flat, args = list(self.leading), list(self.leading)
        flat += [f"{p}__{f}" for p in self.per_call for f in self.types[p]._fields]
        for p, sp in zip(self.bundle_params, spec):
            tp = self.types[p]
            if sp[0] == "per_call":
                args.append(f"{alias_of(tp)}({', '.join(f'{p}__{f}' for f in tp._fields)})")
            elif sp[0] == "values":
                args.append(_unpack_expr("_values", tp, sp[2], alias_of(tp), sp[1], alias_of))
            else:
                args.append(_arrays_expr(p, tp, sp[1], alias_of, flat))
        flat += [f"_h{k}" for k in range(n_homes)] + (["_values"] if has_values else [])
        kname = self.py_func.__name__
        head = f"({', '.join(flat)}):\n"
        body = f"    return {kname}({', '.join(args)})\n"
        name = f"_flat_{kname}_{hashlib.sha1((head + body).encode()).hexdigest()[:12]}"
        source = f"def {name}{head}{body}"
        namespace = {"__name__": self.py_func.__module__, kname: self.kernel}
        namespace.update({alias: cls for cls, alias in classes.items()})
        exec(compile(source, inspect.getfile(self.py_func), "exec"), namespace)
        return njit(namespace[name]), source
