"""Per-sample functions evaluated on struct-of-arrays data, the sample axis last.

The model's ``dynamics`` and ``measurement`` are written for one sample. ``jax.vmap`` over
samples puts the sample axis first, so that every small per-sample array (a 3 x 3 rotation, a
9-vector of stage derivatives) becomes the fast, innermost axis of an XLA array: XLA:CPU then
vectorises poorly, emits a batched library call for every small ``dot_general``, and fuses
expensive primal values (``sin``, ``cos``) into the broadcasts of the tangent computation, so
that they are recomputed for every tangent (docs/benchmarks.md).

This module evaluates the jaxpr of a per-sample function itself, with every value carrying two
trailing batch axes ``(tangent, sample)``: the per-sample shapes stay in front, so concatenates,
slices and transposes only move whole rows of samples, every arithmetic operation runs along
the contiguous sample axis, and small dot_generals become unrolled multiply-adds that fuse
with their neighbours. A batch axis of size one broadcasts. :func:`jacobian` linearises a
function once per sample (``jax.linearize``), materialises the primal residuals so that no
transcendental function is evaluated more than once per sample, and pushes the identity basis
through the linear part along the tangent axis: the exact forward-mode Jacobian, the same
arithmetic as ``jax.jacfwd`` in a better order.

Every primitive is handled; the common ones by the rules below, any other by its own batching
rule (``jax.vmap`` with the batch axes moved to the front and back), so a model may use any
JAX operation. Only the layout of the computation changes, never its arithmetic (sums of
products are accumulated in the order of the contracting index), so results agree with vmap
to rounding.
"""

from __future__ import annotations

import collections
from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.extend.core import Literal

__all__ = ["evaluate", "batched", "per_sample", "jacobian", "mm", "mtm", "mmt"]

_ELEMENTWISE = frozenset(
    """add sub mul div neg sin cos tan asin acos atan atan2 sinh cosh tanh asinh acosh atanh
    exp exp2 log log1p expm1 sqrt rsqrt cbrt pow integer_pow square abs sign floor ceil round
    max min rem select_n eq ne lt le gt ge and or not xor convert_element_type add_any logistic
    erf erfc erf_inv lgamma digamma is_finite nextafter clamp copy copy_p real imag conj
    reduce_precision""".split()
)
# Primitives that wrap a sub-jaxpr evaluated inline (custom derivative rules are irrelevant
# here: the jaxprs evaluated are either primal code or already differentiated).
_CALLS = {
    "jit": "jaxpr", "pjit": "jaxpr", "closed_call": "call_jaxpr", "core_call": "call_jaxpr",
    "custom_jvp_call": "call_jaxpr", "custom_vjp_call": "call_jaxpr", "remat": "jaxpr",
    "checkpoint": "jaxpr",
}
_REDUCE = {
    "reduce_sum": jnp.sum, "reduce_max": jnp.max, "reduce_min": jnp.min, "reduce_prod": jnp.prod,
    "reduce_and": jnp.all, "reduce_or": jnp.any,
}
_UNROLL = 32  # contractions up to this length become unrolled multiply-adds
#: primitives evaluated through their batching rule (no struct-of-arrays rule), by name:
#: a diagnostic for models whose linearisation is slower than expected
FALLBACKS: collections.Counter = collections.Counter()


def _lift(x):
    """An unbatched per-sample value with trailing batch axes (1, 1)."""
    x = jnp.asarray(x)
    return x.reshape(x.shape + (1, 1))


def _full(v, shape, tb):
    """Broadcast ``v`` (per-sample shape ``shape`` or ``()``, two trailing axes) to shape + tb."""
    target = tuple(shape) + tuple(tb)
    if v.shape == target:
        return v
    if v.ndim - 2 == len(shape):
        dims = tuple(range(len(shape) + 2))
    else:
        dims = (len(shape), len(shape) + 1)  # a per-sample scalar
    return lax.broadcast_in_dim(v, target, dims)


def _tb(vals):
    return (max(v.shape[-2] for v in vals), max(v.shape[-1] for v in vals))


def _dot_general(L, R, dimension_numbers, out_dtype):
    (lc, rc), (lb, rb) = dimension_numbers
    ln, rn = L.ndim - 2, R.ndim - 2
    lf = [d for d in range(ln) if d not in lc and d not in lb]
    rf = [d for d in range(rn) if d not in rc and d not in rb]
    L = lax.transpose(L, tuple(lb) + tuple(lf) + tuple(lc) + (ln, ln + 1))
    R = lax.transpose(R, tuple(rb) + tuple(rf) + tuple(rc) + (rn, rn + 1))
    nb, nlf, nrf, nc = len(lb), len(lf), len(rf), len(lc)
    bs, lfs, rfs = L.shape[:nb], L.shape[nb:nb + nlf], R.shape[nb:nb + nrf]
    csize = int(np.prod(L.shape[nb + nlf:nb + nlf + nc])) if nc else 1
    L = L.reshape(bs + lfs + (1,) * nrf + (csize,) + L.shape[-2:])
    R = R.reshape(bs + (1,) * nlf + rfs + (csize,) + R.shape[-2:])
    k = nb + nlf + nrf
    if csize <= _UNROLL:
        out = None
        for c in range(csize):
            term = lax.index_in_dim(L, c, k, keepdims=False) * lax.index_in_dim(R, c, k, keepdims=False)
            out = term if out is None else out + term
    else:
        out = jnp.sum(L * R, axis=k)
    return out if out_dtype is None else out.astype(out_dtype)


def evaluate(jaxpr, consts, args, unroll_dots: bool = False) -> list:
    """Evaluate ``jaxpr`` (per-sample shapes) on values with two trailing batch axes.

    ``args`` and the results have the per-sample shape of the jaxpr's variables followed by
    ``(T, B)``, where either size may be one (broadcast). Constants are unbatched. With
    ``unroll_dots``, small dot_generals become multiply-adds even on unbatched values
    (for code inside a sequential loop, where a library call per product is the cost).
    """
    env = {}

    def read(a):
        return _lift(a.val) if isinstance(a, Literal) else env[a]

    for v, c in zip(jaxpr.constvars, consts):
        env[v] = _lift(c)
    for v, a in zip(jaxpr.invars, args):
        env[v] = a
    for eqn in jaxpr.eqns:
        ins = [read(a) for a in eqn.invars]
        name = eqn.primitive.name
        p = eqn.params
        if name in _CALLS:
            sub = p[_CALLS[name]]
            if hasattr(sub, "jaxpr"):
                res = evaluate(sub.jaxpr, sub.consts, ins, unroll_dots)
            else:
                res = evaluate(sub, (), ins, unroll_dots)
        elif name == "dot_general" and unroll_dots:
            res = [_dot_general(ins[0], ins[1], p["dimension_numbers"], p.get("preferred_element_type"))]
        elif all(v.shape[-2:] == (1, 1) for v in ins):
            out = eqn.primitive.bind(*[v.reshape(v.shape[:-2]) for v in ins], **eqn.primitive.get_bind_params(p))
            res = [_lift(x) for x in (out if eqn.primitive.multiple_results else [out])]
        elif name in _ELEMENTWISE:
            shape = eqn.outvars[0].aval.shape
            tb = _tb(ins)
            res = [eqn.primitive.bind(*[_full(v, shape, tb) for v in ins], **p)]
        elif name == "optimization_barrier":
            res = ins
        elif name == "broadcast_in_dim":
            (v,) = ins
            shape = tuple(p["shape"])
            dims = tuple(p["broadcast_dimensions"]) + (len(shape), len(shape) + 1)
            res = [lax.broadcast_in_dim(v, shape + v.shape[-2:], dims)]
        elif name == "reshape":
            (v,) = ins
            res = [v.reshape(tuple(p["new_sizes"]) + v.shape[-2:])]
        elif name == "squeeze":
            res = [lax.squeeze(ins[0], tuple(p["dimensions"]))]
        elif name == "expand_dims":
            res = [lax.expand_dims(ins[0], tuple(p["dimensions"]))]
        elif name == "slice":
            (v,) = ins
            strides = p["strides"]
            res = [lax.slice(v, tuple(p["start_indices"]) + (0, 0), tuple(p["limit_indices"]) + v.shape[-2:],
                             None if strides is None else tuple(strides) + (1, 1))]
        elif name in ("concatenate", "stack"):
            tb = _tb(ins)
            ops = [_full(v, v.shape[:-2], tb) for v in ins]
            res = [lax.concatenate(ops, p["dimension"]) if name == "concatenate" else jnp.stack(ops, axis=p["axis"])]
        elif name == "unstack":
            (v,) = ins
            res = [lax.index_in_dim(v, i, p["axis"], keepdims=False) for i in range(v.shape[p["axis"]])]
        elif name == "split":
            res = list(lax.split(ins[0], p["sizes"], p["axis"]))
        elif name == "transpose":
            perm = tuple(p["permutation"])
            res = [lax.transpose(ins[0], perm + (len(perm), len(perm) + 1))]
        elif name in _REDUCE:
            res = [_REDUCE[name](ins[0], axis=tuple(p["axes"]))]
        elif name == "dot_general":
            res = [_dot_general(ins[0], ins[1], p["dimension_numbers"], p.get("preferred_element_type"))]
        else:
            # Any other primitive: its own batching rule, batch axes moved to the front.
            FALLBACKS[name] += 1
            bind_params = eqn.primitive.get_bind_params(p)
            tb = _tb(ins)
            ops = [jnp.moveaxis(_full(v, v.shape[:-2], tb), (-2, -1), (0, 1)) for v in ins]

            def one(*a, prim=eqn.primitive, bp=bind_params):
                return prim.bind(*a, **bp)

            out = jax.vmap(jax.vmap(one))(*ops)
            res = [jnp.moveaxis(x, (0, 1), (-2, -1)) for x in (out if eqn.primitive.multiple_results else [out])]
        for o, r in zip(eqn.outvars, res):
            env[o] = r
    return [read(v) for v in jaxpr.outvars]


def materialize(barrier, values):
    """``values`` (a pytree of arrays), computed once and stored before any use.

    XLA fuses cheap producers into every consumer: a primal residual such as ``cos(phi)``,
    broadcast along the tangent axis, would be recomputed for every tangent and every
    element (measured: 135 times per sample and RK4 stage). Passing the values through a
    conditional, on a predicate that is always true at run time but not known to the
    compiler (``barrier``, e.g. ``block_index >= 0``), makes them the outputs of one kernel
    boundary, without a copy per value.
    """
    return lax.cond(barrier, lambda v: v, lambda v: jax.tree_util.tree_map(jnp.zeros_like, v), values)


def _spec(x):
    return jax.ShapeDtypeStruct(np.shape(x), jnp.result_type(x))


def _inputs(args, batched_flags):
    out = []
    for a, b in zip(args, batched_flags):
        a = jnp.asarray(a)
        out.append(a.reshape(a.shape[:-1] + (1, a.shape[-1])) if b else _lift(a))
    return out


def batched(fun: Callable, example: Sequence, batched_flags: Sequence[bool]) -> Callable:
    """``fun`` applied sample-wise to struct-of-arrays data.

    ``example`` gives one sample of each argument (arrays or shape structs); the returned
    function takes the batched arguments with the sample axis appended last and the others as
    they are, and returns the flat list of outputs, each with the sample axis last.
    """
    closed = jax.make_jaxpr(fun)(*example)
    shapes = [v.aval.shape for v in closed.jaxpr.outvars]

    def run(*args):
        B = next(jnp.shape(a)[-1] for a, b in zip(args, batched_flags) if b)
        outs = evaluate(closed.jaxpr, closed.consts, _inputs(args, batched_flags))
        return [_full(o, s, (1, B))[..., 0, :] for o, s in zip(outs, shapes)]

    return run


def per_sample(fun: Callable, example: Sequence) -> Callable:
    """``fun`` on one sample with its small dot_generals unrolled into multiply-adds.

    For the body of a sequential scan (the rollout): there a matrix-vector product of size
    3 is one library call and one kernel boundary; as multiply-adds it fuses with the
    arithmetic around it. Same arithmetic otherwise.
    """
    closed = jax.make_jaxpr(fun)(*example)
    tree = jax.tree_util.tree_structure(jax.eval_shape(fun, *example))

    def run(*args):
        outs = evaluate(closed.jaxpr, closed.consts, [_lift(a) for a in args], unroll_dots=True)
        return jax.tree_util.tree_unflatten(tree, [o.reshape(o.shape[:-2]) for o in outs])

    return run


def jacobian(fun: Callable, example: Sequence, batched_flags: Sequence[bool]) -> Callable:
    """Value and forward-mode Jacobian of ``fun(v, *rest)`` with respect to the vector ``v``.

    Returns ``run(v, *rest, materialize=None) -> (y, J)`` on struct-of-arrays data: ``v`` is
    ``(d, B)`` (``batched_flags[0]`` must be True), ``y`` is ``(m, B)`` and ``J`` is
    ``(m, d, B)``. ``barrier``, a traced boolean that is true at run time, materialises the
    primal residuals and the Jacobian (:func:`materialize`): without it XLA recomputes the
    residuals in every tangent that uses them.
    """
    if not batched_flags[0]:
        raise ValueError("the differentiated argument must be batched")

    treedef = []

    def linear_parts(v, *rest):
        y, f_lin = jax.linearize(lambda v_: fun(v_, *rest), v)
        leaves, tree = jax.tree_util.tree_flatten(f_lin)
        treedef.append(tree)
        return y, leaves

    primal = jax.make_jaxpr(linear_parts)(*example)
    leaf_specs = [jax.ShapeDtypeStruct(a.shape, a.dtype) for a in primal.out_avals[1:]]
    linear = jax.make_jaxpr(lambda leaves, t: jax.tree_util.tree_unflatten(treedef[0], leaves)(t))(
        leaf_specs, _spec(example[0])
    )
    d = int(np.shape(example[0])[0])

    def run(v, *rest, barrier=None):
        outs = evaluate(primal.jaxpr, primal.consts, _inputs((v,) + tuple(rest), batched_flags))
        y, leaves = outs[0], outs[1:]
        B = v.shape[-1]
        if barrier is not None:
            y, leaves = materialize(barrier, (y, list(leaves)))
        basis = jnp.eye(d, dtype=v.dtype).reshape(d, d, 1)
        (J,) = evaluate(linear.jaxpr, linear.consts, list(leaves) + [basis])
        y = _full(y, y.shape[:-2], (1, B))[..., 0, :]
        J = _full(J, J.shape[:-2], (d, B))
        if barrier is not None:
            J = materialize(barrier, J)
        return y, J

    return run


# Small matrix products on struct-of-arrays operands (sample axis last), unrolled over the
# contracting index so that XLA fuses them into the surrounding element-wise code.
def mm(a, b):
    """``a @ b`` per sample: ``(i, k, B) x (k, j, B) -> (i, j, B)``."""
    out = None
    for k in range(a.shape[1]):
        term = a[:, k, None, :] * b[None, k, :, :]
        out = term if out is None else out + term
    return out


def mtm(a, b):
    """``a' @ b`` per sample: ``(k, i, B) x (k, j, B) -> (i, j, B)``."""
    out = None
    for k in range(a.shape[0]):
        term = a[k, :, None, :] * b[k, None, :, :]
        out = term if out is None else out + term
    return out


def mmt(a, b):
    """``a @ b'`` per sample: ``(i, k, B) x (j, k, B) -> (i, j, B)``."""
    out = None
    for k in range(a.shape[1]):
        term = a[:, k, None, :] * b[None, :, k, :]
        out = term if out is None else out + term
    return out
