"""Speed of the thesis's closed loop (bioinspired control, Euler unicycle, process and measurement noise,
UKF, metrics) in biotrack against the same loop written with JAX, with plain numpy and with filterpy,
and against biotrack's previous loop (``--baseline``), on one core and on two.

    pip install -e '.[bench]' && python benchmarks/closed_loop.py [--runs 20000] [--repeats 5] [--baseline SRC]

Each peer runs the same scenario (``circle-noise``: 1000 steps of 10 ms, Q = 1e-6, R = 1e-4, Julier
points with kappa = 1) and is timed end to end, noise drawing included, after a warm-up call (so
compile time is left out); the table gives the median of the repeats. Each cell is measured in a
process of its own, pinned to one core or given two (biotrack's threads, XLA's, numpy's BLAS follow
the cores a process may use). ``--baseline SRC`` is the ``src`` folder of another biotrack checkout
(``git worktree add ../before v0.x``: the scalar loop, one run per thread), measured the same way in
the same run. Where biotrack runs the kernels built with the package for the CPU's x86-64 level
(``biotrack._jit.PREBUILT``), the same loop compiled for this very CPU (``BIOTRACK_PREBUILT=0``) is
measured beside them. The slow peers run fewer runs (stated in the table) and are scaled per robot-step;
every loop is linear in runs x steps. A second table gives biotrack's cost per robot-step over runs,
steps and threads (flat when the time is linear in runs x steps). Also timed: one control cycle (UKF
predict + update + controller) of biotrack's online ``Tracker`` against the same cycle written with
filterpy.
"""

import argparse
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import biotrack
from biotrack.noise.streams import covariance_sqrt, run_generator
from timing import median_time  # benchmarks/timing.py

SCENARIO = "circle-noise"



def _setup():
    sc = biotrack.load_scenario(SCENARIO)
    t = np.arange(sc.steps + 1) * sc.dt
    ref = sc.reference.sample(t)
    c = sc.controller
    ramp = 1.0 - np.exp(-t / c.soft_start_tau) if c.soft_start_tau > 0 else np.ones_like(t)
    Wm, Wc, scale = biotrack.estimation.SigmaPoints(sc.filter.points, sc.filter.kappa).weights(3)
    return {
        "sc": sc, "dt": sc.dt, "steps": sc.steps, "ref": ref.pose, "v_ff": ref.v_d * ramp, "w_ff": ref.w_d * ramp,
        "gains": (c.C2, c.C3, c.A, c.B, c.D), "Q": sc.noise.Q_matrix, "R": sc.noise.R_matrix,
        "L_Q": covariance_sqrt(sc.noise.Q_matrix), "L_R": covariance_sqrt(sc.noise.R_matrix),
        "Wm": Wm, "Wc": Wc, "scale": scale, "start": np.array(sc.start),
    }


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def _control(e_x, e_y, e_th, v_ff, w_ff, v_s, gains, dt):
    """The bioinspired law (3.5-3.10), written out for the peers."""
    C2, C3, A, B, D = gains
    f, g = max(e_x, 0.0), max(-e_x, 0.0)
    v_s = min(max(v_s + dt * (-A * v_s + (B - v_s) * f - (D + v_s) * g), -D), B)
    return v_s + v_ff * math.cos(e_th), w_ff + C2 * v_ff * e_y + C3 * v_ff * math.sin(e_th), v_s


# ---- biotrack ------------------------------------------------------------------------------------


def bench_biotrack(runs, repeats, threads=None, T=None):
    """Seconds per robot-step of ``simulate_metrics`` (the compiled loop), on ``threads`` threads (default: all)."""
    sc = biotrack.load_scenario(SCENARIO, {} if T is None else {"T": T})
    if threads is not None:
        os.environ["BIOTRACK_THREADS"] = str(threads)
    try:
        return median_time(lambda: biotrack.simulate_metrics(sc, runs=runs), repeats) / (runs * sc.steps)
    finally:
        os.environ.pop("BIOTRACK_THREADS", None)


def scaling(runs, repeats):
    """biotrack's cost per robot-step over runs x steps and threads: flat rows mean time linear in the work."""
    T = biotrack.load_scenario(SCENARIO).T
    rows = []
    for threads in (1, None):
        for r, t in ((runs // 8, T), (runs // 4, T), (runs // 2, T), (runs // 4, 2 * T), (runs // 4, 4 * T)):
            steps = biotrack.load_scenario(SCENARIO, {"T": t}).steps
            rows.append((threads or biotrack.sim.batch.threads(), r, steps, bench_biotrack(r, repeats, threads, t)))
    return rows


# ---- filterpy, one robot at a time in Python -----------------------------------------------------


def bench_filterpy(runs, repeats):
    from filterpy.kalman import JulierSigmaPoints, UnscentedKalmanFilter

    s = _setup()
    dt, steps, ref = s["dt"], s["steps"], s["ref"]

    def mean(sigmas, W):
        m = W @ sigmas
        m[2] = _wrap(sigmas[0, 2] + W @ _wrap(sigmas[:, 2] - sigmas[0, 2]))
        return m

    def residual(a, b):
        d = a - b
        d[2] = _wrap(d[2])
        return d

    def fx(x, dt, u):
        return np.array([x[0] + u[0] * dt * math.cos(x[2]), x[1] + u[0] * dt * math.sin(x[2]), _wrap(x[2] + u[1] * dt)])

    def one_run(run):
        draws = run_generator(s["sc"].seed, run).standard_normal((steps + 1, 6))
        lam, mu = draws[:, :3] @ s["L_Q"].T, draws[:, 3:] @ s["L_R"].T
        ukf = UnscentedKalmanFilter(3, 3, dt, hx=lambda x: x.copy(), fx=fx, points=JulierSigmaPoints(3, 1.0),
                                    x_mean_fn=mean, z_mean_fn=mean, residual_x=residual, residual_z=residual)
        ukf.Q, ukf.R = s["Q"], s["R"]
        p = s["start"].copy()
        ukf.x, ukf.P = residual(p + mu[0], np.zeros(3)), s["R"].copy()
        v_s, sq = 0.0, 0.0
        for k in range(steps):
            x = ukf.x
            dx, dy = ref[k, 0] - x[0], ref[k, 1] - x[1]
            c, si = math.cos(x[2]), math.sin(x[2])
            v, w, v_s = _control(c * dx + si * dy, -si * dx + c * dy, _wrap(ref[k, 2] - x[2]), s["v_ff"][k], s["w_ff"][k], v_s, s["gains"], dt)
            p = residual(fx(p, dt, (v, w)) + lam[k], np.zeros(3))
            ukf.predict(u=(v, w))
            ukf.update(residual(p + mu[k + 1], np.zeros(3)))
            sq += (p[0] - ref[k + 1, 0]) ** 2 + (p[1] - ref[k + 1, 1]) ** 2
        return math.sqrt(sq / steps)

    return median_time(lambda: [one_run(r) for r in range(runs)], repeats) / (runs * steps)


def filterpy_cycle_us(repeats=2000):
    """One control cycle with filterpy: UKF predict + update and the bioinspired controller."""
    from filterpy.kalman import JulierSigmaPoints, UnscentedKalmanFilter

    s = _setup()

    def fx(x, dt, u):
        return np.array([x[0] + u[0] * dt * math.cos(x[2]), x[1] + u[0] * dt * math.sin(x[2]), _wrap(x[2] + u[1] * dt)])

    ukf = UnscentedKalmanFilter(3, 3, s["dt"], hx=lambda x: x.copy(), fx=fx, points=JulierSigmaPoints(3, 1.0))
    ukf.Q, ukf.R, ukf.x, ukf.P = s["Q"], s["R"], s["ref"][0].copy(), s["R"].copy()
    v_s, u, times = 0.0, (1.0, 1.0), []
    for k in range(repeats):
        z = s["ref"][k % s["steps"]]
        t0 = time.perf_counter()
        ukf.predict(u=u)
        ukf.update(z)
        x, r = ukf.x, s["ref"][k % s["steps"]]
        dx, dy = r[0] - x[0], r[1] - x[1]
        c, si = math.cos(x[2]), math.sin(x[2])
        v, w, v_s = _control(c * dx + si * dy, -si * dx + c * dy, _wrap(r[2] - x[2]), 1.0, 1.0, v_s, s["gains"], s["dt"])
        u = (v, w)
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e6


def tracker_cycle_us(repeats=2000, pose="array", block=10):
    """One ``Tracker.step(t, z)`` of biotrack's online API (input checks, UKF, reference, controller).

    The measurements of a simulated run are fed in order (the tracker reset at the end of the run);
    ``pose`` is how z comes: "array" (a float64 vector, a row of the run's measurements) or "tuple"
    (three floats, as a driver's message gives them). Steps are timed in blocks of ``block`` so that
    the clock's own cost stays out of the per-step median.
    """
    sc = biotrack.load_scenario(SCENARIO)
    r = biotrack.simulate(sc)
    z = r.measurement[0, : sc.steps]
    steps = list(zip(r.time[: sc.steps], z if pose == "array" else [tuple(row) for row in z.tolist()]))
    tracker = biotrack.Tracker.from_scenario(sc)
    times = []
    while len(times) < repeats // block + 5:
        tracker.reset()
        for lo in range(0, sc.steps - block + 1, block):
            chunk = steps[lo : lo + block]
            t0 = time.perf_counter()
            for t, zk in chunk:
                tracker.step(t, zk)
            times.append((time.perf_counter() - t0) / block)
    return statistics.median(times[5:]) * 1e6  # the first blocks: warm-up


# ---- plain numpy, vectorised over runs -------------------------------------------------------------


def bench_numpy(runs, repeats):
    s = _setup()
    dt, steps, ref, Wm, Wc, scale = s["dt"], s["steps"], s["ref"], s["Wm"], s["Wc"], s["scale"]
    C2, C3, A, B, D = s["gains"]

    def mean(Y, W):  # Y (runs, 7, 3)
        m = np.einsum("i,nij->nj", W, Y)
        m[:, 2] = _wrap(Y[:, 0, 2] + np.einsum("i,ni->n", W, _wrap(Y[:, :, 2] - Y[:, :1, 2])))
        return m

    def transform(Y, W_m, W_c, noise):
        m = mean(Y, W_m)
        d = Y - m[:, None]
        d[..., 2] = _wrap(d[..., 2])
        return m, noise + np.einsum("i,nij,nik->njk", W_c, d, d)

    def sigma(x, P):
        L = np.linalg.cholesky(scale * P)
        Lt = np.swapaxes(L, 1, 2)
        return np.concatenate([x[:, None], x[:, None] + Lt, x[:, None] - Lt], axis=1)

    def loop():
        g = [run_generator(s["sc"].seed, r) for r in range(runs)]
        p = np.tile(s["start"], (runs, 1))
        z = p + np.stack([gi.standard_normal(6) for gi in g])[:, 3:] @ s["L_R"].T
        x, P, v_s, sq = z.copy(), np.tile(s["R"], (runs, 1, 1)), np.zeros(runs), np.zeros(runs)
        for k in range(steps):
            dx, dy = ref[k, 0] - x[:, 0], ref[k, 1] - x[:, 1]
            c, si = np.cos(x[:, 2]), np.sin(x[:, 2])
            e_x, e_y, e_th = c * dx + si * dy, -si * dx + c * dy, _wrap(ref[k, 2] - x[:, 2])
            f, gg = np.maximum(e_x, 0), np.maximum(-e_x, 0)
            v_s = np.clip(v_s + dt * (-A * v_s + (B - v_s) * f - (D + v_s) * gg), -D, B)
            v = v_s + s["v_ff"][k] * np.cos(e_th)
            w = s["w_ff"][k] + C2 * s["v_ff"][k] * e_y + C3 * s["v_ff"][k] * np.sin(e_th)
            draws = np.stack([gi.standard_normal(6) for gi in g])
            p = p + np.stack([v * dt * np.cos(p[:, 2]), v * dt * np.sin(p[:, 2]), w * dt], axis=1) + draws[:, :3] @ s["L_Q"].T
            p[:, 2] = _wrap(p[:, 2])
            z = p + draws[:, 3:] @ s["L_R"].T
            X = sigma(x, P)
            Y = X + np.stack([v[:, None] * dt * np.cos(X[..., 2]), v[:, None] * dt * np.sin(X[..., 2]), np.broadcast_to(w[:, None] * dt, X.shape[:2])], axis=-1)
            x, P = transform(Y, Wm, Wc, s["Q"])
            X = sigma(x, P)
            z_hat, S = transform(X, Wm, Wc, s["R"])
            dX, dZ = X - x[:, None], X - z_hat[:, None]
            dX[..., 2], dZ[..., 2] = _wrap(dX[..., 2]), _wrap(dZ[..., 2])
            K = np.linalg.solve(S, np.einsum("i,nij,nik->nkj", Wc, dX, dZ)).transpose(0, 2, 1)
            y = z - z_hat
            y[:, 2] = _wrap(y[:, 2])
            x = x + np.einsum("nij,nj->ni", K, y)
            x[:, 2] = _wrap(x[:, 2])
            P = P - K @ S @ K.transpose(0, 2, 1)
            sq += (p[:, 0] - ref[k + 1, 0]) ** 2 + (p[:, 1] - ref[k + 1, 1]) ** 2
        return np.sqrt(sq / steps)

    return median_time(loop, repeats) / (runs * steps)


# ---- JAX: lax.scan over steps, vmap over runs, float64, jit -------------------------------------


def bench_jax(runs, repeats):
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    s = _setup()
    dt, Wm, Wc, scale = s["dt"], jnp.asarray(s["Wm"]), jnp.asarray(s["Wc"]), s["scale"]
    C2, C3, A, B, D = s["gains"]
    Q, R, L_Q, L_R = (jnp.asarray(s[k]) for k in ("Q", "R", "L_Q", "L_R"))
    xs = (jnp.asarray(s["ref"][:-1]), jnp.asarray(s["ref"][1:]), jnp.asarray(s["v_ff"][:-1]), jnp.asarray(s["w_ff"][:-1]))

    def wrap(a):
        return (a + jnp.pi) % (2 * jnp.pi) - jnp.pi

    def f(p, v, w):
        return jnp.array([p[0] + v * dt * jnp.cos(p[2]), p[1] + v * dt * jnp.sin(p[2]), wrap(p[2] + w * dt)])

    def transform(Y, noise):
        m = Wm @ Y
        m = m.at[2].set(wrap(Y[0, 2] + Wm @ wrap(Y[:, 2] - Y[0, 2])))
        d = (Y - m).at[:, 2].set(wrap(Y[:, 2] - m[2]))
        return m, noise + (Wc[:, None] * d).T @ d

    def sigma(x, P):
        L = jnp.linalg.cholesky(scale * P).T
        return jnp.concatenate([x[None], x + L, x - L])

    def step(carry, inputs):
        p, x, P, v_s, key, sq = carry
        r, r_next, v_ff, w_ff = inputs
        dx, dy = r[0] - x[0], r[1] - x[1]
        c, si = jnp.cos(x[2]), jnp.sin(x[2])
        e_x, e_y, e_th = c * dx + si * dy, -si * dx + c * dy, wrap(r[2] - x[2])
        v_s = jnp.clip(v_s + dt * (-A * v_s + (B - v_s) * jnp.maximum(e_x, 0) - (D + v_s) * jnp.maximum(-e_x, 0)), -D, B)
        v = v_s + v_ff * jnp.cos(e_th)
        w = w_ff + C2 * v_ff * e_y + C3 * v_ff * jnp.sin(e_th)
        key, k1 = jax.random.split(key)
        d = jax.random.normal(k1, (6,))
        p = f(p, v, w) + L_Q @ d[:3]
        p = p.at[2].set(wrap(p[2]))
        z = (p + L_R @ d[3:]).at[2].set(wrap(p[2] + (L_R @ d[3:])[2]))
        x, P = transform(jax.vmap(lambda q: f(q, v, w))(sigma(x, P)), Q)
        X = sigma(x, P)
        z_hat, S = transform(X, R)
        dX = (X - x).at[:, 2].set(wrap(X[:, 2] - x[2]))
        dZ = (X - z_hat).at[:, 2].set(wrap(X[:, 2] - z_hat[2]))
        K = jnp.linalg.solve(S, ((Wc[:, None] * dX).T @ dZ).T).T
        y = (z - z_hat).at[2].set(wrap(z[2] - z_hat[2]))
        x = x + K @ y
        x = x.at[2].set(wrap(x[2]))
        P = P - K @ S @ K.T
        sq = sq + (p[0] - r_next[0]) ** 2 + (p[1] - r_next[1]) ** 2
        return (p, x, P, v_s, key, sq), None

    def one_run(key):
        key, k0 = jax.random.split(key)
        start = jnp.asarray(s["start"])
        z0 = start + L_R @ jax.random.normal(k0, (3,))
        carry, _ = jax.lax.scan(step, (start, z0, R, 0.0, key, 0.0), xs)
        return jnp.sqrt(carry[5] / s["steps"])

    batch = jax.jit(jax.vmap(one_run))
    keys = jax.random.split(jax.random.PRNGKey(0), runs)
    return median_time(lambda: batch(keys).block_until_ready(), repeats) / (runs * s["steps"])


# ---- the table ------------------------------------------------------------------------------------


PEERS = {
    "biotrack": "biotrack (loop in SIMD lanes)",
    "native": "biotrack compiled for this very CPU",
    "before": "biotrack before (--baseline)",
    "jax": "JAX (lax.scan + vmap, float64, jit)",
    "numpy": "plain numpy (vectorised over runs)",
    "filterpy": "filterpy UKF, one robot at a time",
}


def _cell(peer, runs, repeats):
    """Seconds per robot-step of one peer, in this process (its cores already set by the caller)."""
    if peer in ("biotrack", "native", "before"):
        return bench_biotrack(runs, repeats)
    return {"jax": bench_jax, "numpy": bench_numpy, "filterpy": bench_filterpy}[peer](runs, repeats)


def _measure_apart(peer, runs, repeats, cores, src=None):
    """``_cell`` in a fresh process on the first ``cores`` cores this one may use (``src``: another biotrack)."""
    env = dict(os.environ)
    if src:
        env["PYTHONPATH"] = str(Path(src).resolve())
    if peer == "native":  # not the kernels built with the package for the CPU's x86-64 level (biotrack._jit.PREBUILT)
        env["BIOTRACK_PREBUILT"] = "0"
    cpus = sorted(os.sched_getaffinity(0))[:cores] if hasattr(os, "sched_getaffinity") else None
    code = ("import os, sys, json; sys.path.insert(0, {here!r}); "
            "cpus = {cpus!r}; cpus and os.sched_setaffinity(0, cpus); "
            "import closed_loop; print(json.dumps(closed_loop._cell({peer!r}, {runs}, {repeats})))")
    code = code.format(here=str(Path(__file__).parent), cpus=cpus, peer=peer, runs=runs, repeats=repeats)
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"{peer} on {cores} core(s) failed:\n{done.stderr[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=20_000, help="runs for biotrack (default 20000)")
    ap.add_argument("--jax-runs", type=int, default=2000)
    ap.add_argument("--numpy-runs", type=int, default=1000)
    ap.add_argument("--filterpy-runs", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--baseline", help="the src folder of another biotrack checkout (the previous loop), measured beside this one")
    ap.add_argument("--no-scaling", action="store_true", help="leave out the table of biotrack over runs, steps and threads")
    args = ap.parse_args(argv)
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    both = min(2, cpus)
    print(f"{cpus}-core {platform.machine()}, Python {platform.python_version()}, numpy {np.__version__}; "
          f"{SCENARIO}: 1000 steps a run; median of {args.repeats} repeats, each cell a process of its own")
    from biotrack import _jit

    level = _jit.LEVEL
    print(f"biotrack's kernels: {'built with the package for ' + level if level else 'compiled for this CPU'} ({_jit.llvmlite.binding.get_host_cpu_name()})")
    plan = [("biotrack", args.runs, None), ("native", args.runs if level else 0, None), ("before", args.runs // 4, args.baseline), ("jax", args.jax_runs, None),
            ("numpy", args.numpy_runs, None), ("filterpy", args.filterpy_runs, None)]
    rows = []
    for peer, runs, src in plan:
        if (peer == "before" and not src) or not runs:
            continue
        reps = args.repeats if peer in ("biotrack", "native", "before", "jax") else max(1, args.repeats // 2)
        rows.append((peer, runs, [_measure_apart(peer, runs, reps, cores, src) for cores in (1, both)]))
    ours = rows[0][2]
    print(f"\n{'closed loop':38s} {'runs':>6s} {'1 core: steps/s':>16s} {f'{both} cores: steps/s':>17s} {'biotrack is (1 / ' + str(both) + ')':>22s}")
    for peer, runs, (one, two) in rows:
        ratio = f"{one / ours[0]:.3g}x / {two / ours[1]:.3g}x"
        print(f"{PEERS[peer]:38s} {runs:6d} {1 / one:16.3g} {1 / two:17.3g} {ratio:>22s}")
    print(f"second core: {ours[0] / ours[1]:.2f}x one core's throughput")
    if not args.no_scaling:
        print(f"\n{'biotrack scaling: threads':26s} {'runs':>6s} {'steps':>6s} {'µs/robot-step':>14s}")
        for threads, runs, steps, per_step in scaling(args.runs, max(1, args.repeats // 2)):
            print(f"{threads:26d} {runs:6d} {steps:6d} {per_step * 1e6:14.3g}")
    tracker, tracker_tuple, filterpy = tracker_cycle_us(), tracker_cycle_us(pose="tuple"), filterpy_cycle_us()
    print(f"\n{'control cycle (predict + update + control)':44s} {'median µs':>10s}")
    print(f"{'biotrack Tracker.step(t, z)':44s} {tracker:10.3g}")
    print(f"{'biotrack Tracker.step(t, z), z a tuple':44s} {tracker_tuple:10.3g}")
    print(f"{'filterpy UKF + the law in Python':44s} {filterpy:10.3g}   (Tracker is {filterpy / tracker:.3g}x faster)")


if __name__ == "__main__":
    sys.exit(main())
