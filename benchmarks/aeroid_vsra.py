"""aeroid (bench extra) filter-error identification of the VSRA model, for the timing in docs/benchmarks.md.

aeroid integrates a Python model sample by sample, so the 9-state model of Eqs. (16)-(18)
is ported to NumPy here. Its process noise is additive on the states (a continuous PSD), so
the rate-gyro and accelerometer noise become PSDs of the attitudes and velocities,
sigma^2 dt. Usage (in an environment with aeroid installed):

    python benchmarks/aeroid_vsra.py [DURATION_S]
"""
import time, sys, numpy as np
import aeroid
from smoothid.aircraft.simulate import vsra_case, DEFAULT_RADARS
G0 = 9.80665
NAMES = ["p.bias","q.bias","r.bias","ax.bias","ay.bias","az.bias","phi.bias","psi.bias","phi.scale"]
OUT = ["phi","theta","psi"] + [f"{s}_{k}" for s in DEFAULT_RADARS for k in ("range","bearing","elevation")]
def dyn(t, x, u, prm):
    phi, th, psi = x[0], x[1], x[2]
    p, q, r = u[0]-prm["p.bias"], u[1]-prm["q.bias"], u[2]-prm["r.bias"]
    a = np.array([u[3]-prm["ax.bias"], u[4]-prm["ay.bias"], u[5]-prm["az.bias"]])
    cph, sph, cth, sth, cps, sps = np.cos(phi), np.sin(phi), np.cos(th), np.sin(th), np.cos(psi), np.sin(psi)
    T = np.array([[cth*cps, sph*sth*cps-cph*sps, cph*sth*cps+sph*sps],[cth*sps, sph*sth*sps+cph*cps, cph*sth*sps-sph*cps],[sth, -sph*cth, -cph*cth]])
    acc = T @ a - np.array([0, 0, G0])
    return np.array([p + (q*sph + r*cph)*sth/cth, q*cph - r*sph, (q*sph + r*cph)/cth, x[6], x[7], x[8], acc[0], acc[1], acc[2]])
def meas(t, x, u, prm):
    out = [prm["phi.scale"]*x[0] + prm["phi.bias"], x[1], np.mod(x[2], 2*np.pi) + prm["psi.bias"]]
    for s, pos in DEFAULT_RADARS.items():
        d = x[3:6] - np.asarray(pos); R = np.sqrt(d @ d)
        out += [R, np.mod(np.arctan2(d[1], d[0]), 2*np.pi), np.arcsin(d[2]/R)]
    return np.array(out)
dur = float(sys.argv[1]) if len(sys.argv) > 1 else 145.0
sim = vsra_case(seed=0, duration=dur)
states = ("phi","theta","psi","x","y","h","xdot","ydot","hdot")
model = aeroid.Model(states=states, controls=("p","q","r","ax","ay","az"),
                     parameters={n: (1.0 if n.endswith("scale") else 0.0) for n in NAMES},
                     dynamics=dyn, outputs=tuple(OUT), measurement=meas, name="vsra9")
data = aeroid.FlightData(time=sim.time, channels={c: sim.data[c].to_numpy() for c in sim.data.columns if c != "time"})
dt = 0.05
pn = {"phi": sim.noise["p"]**2*dt, "theta": sim.noise["q"]**2*dt, "psi": sim.noise["r"]**2*dt,
      "x": 1e-6, "y": 1e-6, "h": 1e-6, "xdot": sim.noise["ax"]**2*dt, "ydot": sim.noise["ay"]**2*dt, "hdot": sim.noise["az"]**2*dt}
mn = {o: sim.noise[o]**2 for o in OUT}
x0 = sim.truth_states.iloc[0][list(states)].to_numpy(dtype=float)
t0 = time.perf_counter()
res = aeroid.identify(model, data, NAMES, method="filter_error", x0=x0, process_noise=pn, measurement_noise=mn,
                      initial_guess={n: (1.0 if n.endswith("scale") else 1e-4) for n in NAMES})
wall = time.perf_counter() - t0
print("aeroid filter_error wall %.1f s for N=%d" % (wall, len(sim.time)))
print(res.summary() if hasattr(res, "summary") else res)
