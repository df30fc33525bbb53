"""Profile of the backward information filter step: solver and product variants (docs/benchmarks.md).

    .venv/bin/python benchmarks/profile_backward.py
"""
import time, numpy as np, jax, jax.numpy as jnp
from jax import lax
import smoothid  # noqa: F401  (float64)
from smoothid.engine.smoother import _mm, _spd_solve
N=36000; n=9; q=6
rng=np.random.default_rng(0)
A=jnp.asarray(np.eye(n)+0.01*rng.normal(size=(N-1,n,n))); Gt=jnp.asarray(0.05*rng.normal(size=(N-1,n,q)))
r=rng.normal(size=(N,15,n)); iS=jnp.asarray(np.einsum('kmi,kmj->kij',r,r)); iy=jnp.asarray(rng.normal(size=(N,n))); Gw=jnp.asarray(rng.normal(size=(N-1,n)))
def make(solver, mm):
    def step(c, inp):
        S,y=c; Ak,Gk,Gwk,iSk,iyk=inp
        SGt=mm(S,Gk); P=jnp.eye(q)+mm(Gk.T,SGt)
        rhs=jnp.concatenate([SGt.T, mm(Gk.T,y)[:,None], mm(SGt.T,Gwk)[:,None]],axis=1)
        X=solver(P,rhs); Kt,wB,Z=X[:,:n],X[:,n],X[:,n+1]
        v=y+mm(S,Gwk); yp=mm(Ak.T, v-mm(SGt,wB+Z)); Sp=mm(mm(Ak.T,S-mm(SGt,Kt)),Ak)
        Sn=Sp+iSk; Sn=0.5*(Sn+Sn.T)
        return (Sn,yp+iyk),(Sn,yp+iyk,Kt,wB)
    return jax.jit(lambda: lax.scan(step,(iS[-1],iy[-1]),(A,Gt,Gw,iS[:-1],iy[:-1]),reverse=True))
def cho(P,B):
    L=jnp.linalg.cholesky(P); return jax.scipy.linalg.cho_solve((L,True),B)
def matmul(a,b): return a@b
def best(f):
    jax.block_until_ready(f()); ts=[]
    for _ in range(5):
        t0=time.perf_counter(); jax.block_until_ready(f()); ts.append(time.perf_counter()-t0)
    return min(ts)/N*1e6
for name,s,m in [("unrolled+ew",_spd_solve,_mm),("cho+ew",cho,_mm),("unrolled+@",_spd_solve,matmul),("solve+ew",jnp.linalg.solve,_mm)]:
    print(name, "%.2f us"%best(make(s,m)))
