"""Profile of the linearisation: primal map, Jacobian variants, chunked vmap (docs/benchmarks.md).

    .venv/bin/python benchmarks/profile_linearize.py
"""
import time, jax, jax.numpy as jnp
import smoothid  # noqa: F401  (float64)
from smoothid.aircraft.kinematic import kinematic_model
from smoothid.aircraft.simulate import DEFAULT_RADARS, vsra_case
from smoothid.engine.discretize import Discretization
from smoothid.engine.problem import make_data
from smoothid.engine.smoother import discrete_map, rollout
OUT = ("phi","theta","psi","V","alpha","beta","vn","ve","vd","radar1_range","radar1_bearing","radar1_elevation","radar2_range","radar2_bearing","radar2_elevation")
N=36000
sim = vsra_case(seed=0, rate_hz=(N-1)/145.0, extra_outputs=("V","alpha","beta","vn","ve","vd"))
m = kinematic_model(OUT, radars=DEFAULT_RADARS); disc=Discretization()
data = make_data(sim.time, sim.data[list(m.inputs)].to_numpy(), sim.data[list(OUT)].to_numpy())
th = m.default_full_parameters(); theta = m.split(th)[0]
x0 = jnp.asarray(sim.truth_states.iloc[0][list(m.states)].to_numpy(dtype=float)); w = jnp.zeros((N-1,6))
xs = jax.jit(lambda: rollout(m, disc, x0, w, th, data))()
f_d = discrete_map(m, disc)
def best(f,*a):
    jax.block_until_ready(f(*a)); ts=[]
    for _ in range(5):
        t0=time.perf_counter(); jax.block_until_ready(f(*a)); ts.append(time.perf_counter()-t0)
    return min(ts)/N*1e6
AG = jax.jit(lambda xs,w: jax.vmap(jax.jacfwd(f_d, argnums=(0,3)), in_axes=(0,0,0,0,None,0,0))(xs[:-1], data.u[:-1], data.u[1:], w, theta, data.t[:-1], data.dt))
Hj = jax.jit(lambda xs: jax.vmap(jax.jacfwd(m.outputs_with_errors), in_axes=(0,0,None,0))(xs, data.u, th, data.t))
def fxw(v, u0,u1,t,dt): return f_d(v[:9], u0,u1,v[9:],theta,t,dt)
AG2 = jax.jit(lambda xs,w: jax.vmap(jax.jacfwd(fxw), in_axes=(0,0,0,0,0))(jnp.concatenate([xs[:-1],w],1), data.u[:-1], data.u[1:], data.t[:-1], data.dt))
fc = jax.jit(lambda xs,w: jax.vmap(f_d, in_axes=(0,0,0,0,None,0,0))(xs[:-1], data.u[:-1], data.u[1:], w, theta, data.t[:-1], data.dt))
# jvp with basis, batched tangents vmapped
def AG3f(xs,w):
    E = jnp.eye(15)
    def one(x,u0,u1,wk,t,dt):
        def push(e): return jax.jvp(lambda v: fxw(v,u0,u1,t,dt), (jnp.concatenate([x,wk]),), (e,))[1]
        return jax.vmap(push)(E)
    return jax.vmap(one)(xs[:-1], data.u[:-1], data.u[1:], w, data.t[:-1], data.dt)
AG3 = jax.jit(AG3f)
print("f_d primal %.2f"%best(fc,xs,w), "AG %.2f"%best(AG,xs,w), "AG concat %.2f"%best(AG2,xs,w), "AG jvp-vmap %.2f"%best(AG3,xs,w), "H %.2f"%best(Hj,xs))
def chunked(fn, B):
    def run(*args):
        n = args[0].shape[0]; pad = (-n) % B
        padded = [jnp.concatenate([a, jnp.repeat(a[-1:], pad, 0)], 0) if pad else a for a in args]
        resh = [a.reshape((-1, B) + a.shape[1:]) for a in padded]
        out = jax.lax.map(lambda c: jax.vmap(fn)(*c), tuple(resh))
        return jax.tree_util.tree_map(lambda o: o.reshape((-1,) + o.shape[2:])[:n], out)
    return run
jf = jax.jacfwd(fxw)
for B in (64, 256, 1024, 4096):
    g = jax.jit(lambda xs,w,B=B: chunked(jf, B)(jnp.concatenate([xs[:-1],w],1), data.u[:-1], data.u[1:], data.t[:-1], data.dt))
    print(B, "AG chunked %.2f"%best(g,xs,w))
