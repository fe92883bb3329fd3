"""Linear operator base: explicit shapes, checked ``forward``/``adjoint``, stacking, dense form.

A camera's optics maps a light field ``l`` of shape ``ishape = (V, U, H, W)`` (times a
trailing channel axis, which the optics never mixes) to sensor images of shape
``oshape = (S, Hs, Ws)`` (times the same channel axis).  Subclasses implement
``_forward(x)`` on ``(V, U, H, W, C)`` arrays and ``_adjoint(y)`` on ``(S, Hs, Ws, C)`` arrays;
the public methods check shapes and name the operator in errors.
"""

from __future__ import annotations

import numpy as np

from ..errors import LfsimError


class LinearOperator:
    """Base class of every forward model.

    Attributes
    ----------
    name : str
    ishape : tuple (V, U, H, W)
    oshape : tuple (S, Hs, Ws)
    """

    name = "operator"

    def __init__(self, ishape, oshape, name: str | None = None):
        self.ishape = tuple(int(i) for i in ishape)
        self.oshape = tuple(int(o) for o in oshape)
        if name:
            self.name = name

    # -- sizes ---------------------------------------------------------------------------
    @property
    def n(self) -> int:
        return int(np.prod(self.ishape))

    @property
    def m(self) -> int:
        return int(np.prod(self.oshape))

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r}, {self.ishape} -> {self.oshape})"

    # -- checked application -------------------------------------------------------------
    def _check(self, x, shape, what):
        x = np.asarray(x)
        if x.shape == shape:
            return x[..., None].astype(np.float32, copy=False), True
        if x.ndim == len(shape) + 1 and x.shape[:-1] == shape:
            return x.astype(np.float32, copy=False), False
        raise LfsimError(f"{self.name}: {what} has shape {x.shape}, expected {shape} or {shape} + (C,)")

    def forward(self, x) -> np.ndarray:
        """Apply the optics to a light field (V, U, H, W[, C]) -> (S, Hs, Ws[, C])."""
        x, squeeze = self._check(x, self.ishape, "light field")
        y = self._forward(x)
        return y[..., 0] if squeeze else y

    def adjoint(self, y) -> np.ndarray:
        """Apply the transpose to sensor images (S, Hs, Ws[, C]) -> (V, U, H, W[, C])."""
        y, squeeze = self._check(y, self.oshape, "sensor images")
        x = self._adjoint(y)
        return x[..., 0] if squeeze else x

    __call__ = forward

    @property
    def T(self) -> "LinearOperator":
        return _Adjoint(self)

    def _forward(self, x):  # pragma: no cover - abstract
        raise NotImplementedError

    def _adjoint(self, y):  # pragma: no cover - abstract
        raise NotImplementedError

    # -- dense form ----------------------------------------------------------------------
    def to_dense(self, max_entries: int = 50_000_000) -> np.ndarray:
        """The (m, n) matrix (C-order flattening of oshape and ishape), for small sizes."""
        if self.m * self.n > max_entries:
            raise LfsimError(f"{self.name}: dense matrix of {self.m}x{self.n} is too large; use patch_matrix")
        eye = np.eye(self.n, dtype=np.float32).reshape(self.n, *self.ishape).transpose(*range(1, 5), 0)
        cols = self._forward(eye)  # (S, Hs, Ws, n)
        return cols.reshape(self.m, self.n)

    # -- tau -----------------------------------------------------------------------------
    def tau(self) -> float:
        """Mean light transmission: sensor signal of a uniform unit light field, per shot."""
        ones = np.ones(self.ishape + (1,), np.float32)
        return float(self._forward(ones).mean())


class _Adjoint(LinearOperator):
    def __init__(self, op: LinearOperator):
        super().__init__(op.oshape, op.ishape, name=f"{op.name}.T")
        self.op = op

    def forward(self, x):
        return self.op.adjoint(x)

    def adjoint(self, y):
        return self.op.forward(y)


def check_stackable(ops) -> list:
    """``ops`` as a list, checked to be shots of one light field: at least one operator, all
    taking the same light field shape and making images of the same size (the shots of
    :class:`Stacked` and of :func:`lfsim.optics.pixelwise.stack_shots`)."""
    ops = list(ops)
    if not ops:
        raise LfsimError("stack: no operators given")
    ish = ops[0].ishape
    for o in ops:
        if o.ishape != ish:
            raise LfsimError(f"stack: {o.name} takes {o.ishape}, {ops[0].name} takes {ish}")
        if o.oshape[1:] != ops[0].oshape[1:]:
            raise LfsimError(f"stack: {o.name} makes {o.oshape}, {ops[0].name} makes {ops[0].oshape}")
    return ops


def stack_name(ops) -> str:
    """The default name of stacked shots: the operators' names joined by ``+``."""
    return "+".join(o.name for o in ops)


class Stacked(LinearOperator):
    """Several shots of the same light field: the operators' outputs stacked along S."""

    def __init__(self, ops: list[LinearOperator], name: str | None = None):
        ops = check_stackable(ops)
        S = sum(o.oshape[0] for o in ops)
        super().__init__(ops[0].ishape, (S,) + ops[0].oshape[1:], name or stack_name(ops))
        self.ops = ops

    def _forward(self, x):
        return np.concatenate([o._forward(x) for o in self.ops], axis=0)

    def _adjoint(self, y):
        out, k = 0, 0
        for o in self.ops:
            s = o.oshape[0]
            out = out + o._adjoint(y[k:k + s])
            k += s
        return out


def dottest(op: LinearOperator, rng: np.random.Generator, channels: int = 1) -> float:
    """Relative dot-product adjoint error ``|<Ax, y> - <x, A^T y>| / max(|.|, |.|)``."""
    x = rng.standard_normal(op.ishape + (channels,)).astype(np.float32)
    y = rng.standard_normal(op.oshape + (channels,)).astype(np.float32)
    a = float(np.vdot(op.forward(x).astype(np.float64), y.astype(np.float64)))
    b = float(np.vdot(x.astype(np.float64), op.adjoint(y).astype(np.float64)))
    return abs(a - b) / max(abs(a), abs(b), 1e-30)
