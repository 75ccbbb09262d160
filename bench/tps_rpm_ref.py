"""Plain numpy TPS-RPM (Chui & Rangarajan 2000), the reference that ropeline's TPS-RPM bench
(stages/vision/benches/tps.rs) times in the same run.

The usual schedule: geometric annealing over `temperatures` steps from `t_init` to `t_final`, one
soft-assign and one TPS fit per temperature, `sinkhorn_iters` alternating row and column
normalisations of the (N+1)x(K+1) match matrix with an outlier row and column. The TPS is refit each
step by solving the bordered system [K + l1 I, P; P^T, 0] with `numpy.linalg.solve`, then its affine
part is pulled toward the identity with weight l2. Parameters are in the same normalised units as
ropeline's `TpsRpmConfig` (both sets centred on their joint centroid and scaled to RMS radius 1),
so both sides solve the same problem.

Usage: tps_rpm_ref.py INPUT.json  (prints one JSON object on stdout)

INPUT: {"config": {"t_init", "t_final", "temperatures", "sinkhorn_iters", "bending", "affine",
"min_regularisation", "outlier_distance"}, "repeats": R, "pairs": [{"a": [[x, y], ...],
"b": [[x, y], ...]}, ...]}. OUTPUT: {"numpy": version, "results": [{"points": N, "ms": median
milliseconds per registration over R runs, "repeats": R, "mean_deformation": mean |a_i - b_match|
in input units}]}.
"""

import json
import sys
import time

import numpy as np


def tps_kernel(p, q):
    """U(r) = r^2 log r between every point of p and every point of q (0 at r = 0)."""
    r2 = ((p[:, None, :] - q[None, :, :]) ** 2).sum(-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = 0.5 * r2 * np.log(r2)
    u[r2 < 1e-300] = 0.0
    return u


def register(a, b, cfg):
    """Registers a onto b; returns (warped a, index of the nearest b for each a), input units."""
    both = np.vstack([a, b])
    centre = both.mean(0)
    scale = np.sqrt(((both - centre) ** 2).sum(1).mean())
    x = (a - centre) / scale
    y = (b - centre) / scale
    n, k = len(x), len(y)
    kernel = tps_kernel(x, x)
    p = np.hstack([np.ones((n, 1)), x])
    c = np.zeros((n, 3))
    d = np.eye(3)
    delta2 = cfg["outlier_distance"] ** 2
    for t in np.geomspace(cfg["t_init"], cfg["t_final"], cfg["temperatures"]):
        fx = p @ d + kernel @ c
        dist2 = ((fx[:, None, 1:] - y[None, :, :]) ** 2).sum(-1)
        m = np.zeros((n + 1, k + 1))
        m[:n, :k] = np.exp(-dist2 / (2.0 * t))
        m[:n, k] = np.exp(-delta2 / (2.0 * t))
        m[n, :k] = np.exp(-delta2 / (2.0 * t))
        for _ in range(cfg["sinkhorn_iters"]):
            m[:n] /= m[:n].sum(1, keepdims=True)
            m[:, :k] /= m[:, :k].sum(0, keepdims=True)
        mass = m[:n].sum(1, keepdims=True)
        target = (m[:n, :k] @ y + m[:n, k:] * fx[:, 1:]) / mass
        yh = np.hstack([np.ones((n, 1)), target])
        l1 = max(cfg["bending"] * t / cfg["t_init"], cfg["min_regularisation"]) * n
        l2 = max(cfg["affine"] * t / cfg["t_init"], cfg["min_regularisation"]) * n
        bordered = np.zeros((n + 3, n + 3))
        bordered[:n, :n] = kernel + l1 * np.eye(n)
        bordered[:n, n:] = p
        bordered[n:, :n] = p.T
        rhs = np.vstack([yh, np.zeros((3, 3))])
        c = np.linalg.solve(bordered, rhs)[:n]
        d = np.linalg.solve(p.T @ p + l2 * np.eye(3), p.T @ (yh - kernel @ c) + l2 * np.eye(3))
    fx = (p @ d + kernel @ c)[:, 1:]
    matches = ((fx[:, None, :] - y[None, :, :]) ** 2).sum(-1).argmin(1)
    return fx * scale + centre, matches


def main():
    with open(sys.argv[1]) as f:
        spec = json.load(f)
    cfg, repeats = spec["config"], spec["repeats"]
    results = []
    for pair in spec["pairs"]:
        a = np.asarray(pair["a"], dtype=np.float64)
        b = np.asarray(pair["b"], dtype=np.float64)
        register(a, b, cfg)  # warm-up
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            _, matches = register(a, b, cfg)
            times.append(time.perf_counter() - start)
        deformation = np.sqrt(((a - b[matches]) ** 2).sum(1)).mean()
        results.append(
            {
                "points": len(a),
                "ms": 1e3 * float(np.median(times)),
                "repeats": repeats,
                "mean_deformation": float(deformation),
            }
        )
    json.dump({"numpy": np.__version__, "results": results}, sys.stdout)
    print()


if __name__ == "__main__":
    main()
