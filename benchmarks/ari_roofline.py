"""Where the fused ``ari2017`` (numba, ``rawfield.isp.kernels.ari``) spends its time, against this CPU's limits.

In one run, 2 threads, run it alone:

1. the machine: float64 matrix-multiply rate (numpy's BLAS: the FMA peak a real kernel reaches) and
   streamed memory bandwidth (a numba triad over three 134 MB arrays);
2. ``ari_planes`` on square noise mosaics of several sides (untiled), each numba pass timed from the
   Python driver, and the floating-point operations each pass performs, counted from its source
   (:data:`FLOPS`: per element of the planes it sweeps, less what it skips on rows without samples)
   over the elements of every call;
3. the fused Menon kernel on the same 1 MP mosaic, the target's unit (``ari2017`` at ≤ 10× its time).

From these: the compute bound of the method as implemented (counted operations at the BLAS rate) in
ms/MP and × Menon. Writes ``ari_roofline.json`` / ``.md`` under
``benchmarks/results/`` (or ``--out``).
"""

from __future__ import annotations

import argparse
import collections
import functools
import time
from pathlib import Path

import numpy as np
from _common import ROOT, best_of, write_results
from numba import get_num_threads, njit, prange

import rawfield.isp.kernels.ari as A
from rawfield.isp.kernels.menon import menon_planes


def _off(flags: np.ndarray) -> float:
    """Share of a pass's rows that a kernel skips (its ``(C, H)`` row flags false)."""
    return float(np.mean(~flags))


def _coefficients_hv_flops(a) -> float:
    """Per lead channel: running column sums of 6 moments (add + remove a row: 2 × 15) and their 6
    prefix sums, shared with its partner; per channel: the RI fit (16) and the residual weight (32);
    MLRI: 3 more moments (2 × 8), 3 prefix sums and its slope (7). Rows without samples add nothing."""
    p, sampled, lead, partner, mlri = a[1], a[7], a[8], a[9], a[12]
    px, on = p[0].size, sampled.mean(-1)
    n = 0.0
    for c in lead:
        q = partner[c]
        rows = (sampled[c] | sampled[q]).mean() if q >= 0 else on[c]
        n += px * (30 * rows + 6)
    n += p.size * 48
    if mlri:
        n += px * sum(16 * on[c] + 10 for c in range(len(p)))
    return n


# operations per element of the swept planes a kernel performs, counted from its source (a multiply,
# add, compare, abs, division or square root each count 1); ``args`` are the call's arguments
FLOPS = {
    "_coefficients_hv": _coefficients_hv_flops,
    # 3 sums (2 × 6), 3 prefix sums, a̅·I + b̅ (10); the last two only on rows whose output is used
    "_tentative_hv": lambda a: a[7].size * (25 - 13 * _off(a[3])),
    # estimate (13), |criterion| (4), |its gradient| (7); the horizontal pass copies the unused rows
    "_update": lambda a: a[0].size * 24 * (1.0 if a[7] else 1 - _off(a[6])),
    "_keep_best": lambda a: a[3][0].size * 7,  # per pixel
    "_conv": lambda a: a[4].size * (2 * len(a[3]) - 1),  # taps × (multiply, add)
    "_box_diag": lambda a: a[3].size * (2 * a[1] + 1) + a[4].size * (2 * a[2] + 1),  # line sums
    "_moments": lambda a: a[0].size * 8,
    "_lap_moments": lambda a: a[0].size * 4,
    "_coefficients": lambda a: a[0][0].size * (30 if a[2] else 34),
    "_tentative": lambda a: a[1].size * 5,
}


@njit(parallel=True, cache=True)
def _triad(a, b, c, s):
    for i in prange(a.size):
        a[i] = b[i] + s * c[i]


def machine() -> dict:
    n = 1 << 24
    a, b, c = np.zeros(n), np.ones(n), np.ones(n)
    _triad(a, b, c, 2.0)
    t_triad = best_of(lambda: _triad(a, b, c, 2.0), 10)
    m = np.random.default_rng(0).standard_normal((2048, 2048))
    m @ m
    t_mm = best_of(lambda: m @ m, 5)
    return {"triad_gb_s": 3 * 8 * n / t_triad / 1e9, "dgemm_gflop_s": 2 * 2048**3 / t_mm / 1e9}


def profile(side: int, rng: np.random.Generator) -> dict:
    """Time and counted operations of each pass of one untiled ``ari_planes`` call."""
    secs, flops = collections.defaultdict(float), collections.defaultdict(float)
    originals = {name: getattr(A, name) for name in FLOPS}

    def wrap(name, f):
        @functools.wraps(f)
        def g(*args):
            t = time.perf_counter()
            r = f(*args)
            secs[name] += time.perf_counter() - t
            flops[name] += FLOPS[name](args)
            return r
        return g

    try:
        for name, f in originals.items():
            setattr(A, name, wrap(name, f))
        x = rng.uniform(0, 1, (side, side))
        t = time.perf_counter()
        A.ari_planes(x, "RGGB", tile=0)
        total = time.perf_counter() - t
    finally:
        for name, f in originals.items():
            setattr(A, name, f)
    mp = side * side / 1e6
    return {"side": side, "ms_per_mp": total / mp * 1e3, "flops_per_px": sum(flops.values()) / (mp * 1e6),
            "passes_ms_per_mp": {k: v / mp * 1e3 for k, v in sorted(secs.items(), key=lambda kv: -kv[1])},
            "passes_gflop_s": {k: flops[k] / secs[k] / 1e9 for k in secs if flops[k] > 0},
            "glue_ms_per_mp": (total - sum(secs.values())) / mp * 1e3}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sides", default="128,256,512,1024")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    A.ari_planes(rng.uniform(0, 1, (64, 64)), "RGGB", tile=0)  # compile
    mach = machine()
    runs = [profile(int(s), rng) for s in args.sides.split(",")]
    x = rng.uniform(0, 1, (1024, 1024)).astype(np.float32)
    menon_planes(x, "RGGB")
    menon = best_of(lambda: menon_planes(x, "RGGB"), 5) / (x.size / 1e6) * 1e3
    big = runs[-1]
    bound = big["flops_per_px"] / mach["dgemm_gflop_s"]  # ms/MP: flops/px × 1e6 px / (GFLOP/s × 1e9) in ms
    lines = [f"# Fused ari2017 against this CPU's limits ({get_num_threads()} threads)", "",
             f"- machine: float64 matrix multiply {mach['dgemm_gflop_s']:.1f} GFLOP/s (numpy BLAS), streamed "
             f"bandwidth {mach['triad_gb_s']:.1f} GB/s (triad)",
             f"- fused Menon (numba `menon_planes`), 1 MP: {menon:.1f} ms/MP; the target, 10×: {10 * menon:.0f} ms/MP",
             "", "| side px | ms/MP | × Menon | counted flops/px | GFLOP/s achieved | numpy glue ms/MP |",
             "|---|---|---|---|---|---|"]
    for r in runs:
        lines.append(f"| {r['side']} | {r['ms_per_mp']:.0f} | {r['ms_per_mp'] / menon:.0f} | "
                     f"{r['flops_per_px']:.0f} | {r['flops_per_px'] / r['ms_per_mp']:.2f} | "
                     f"{r['glue_ms_per_mp']:.0f} |")
    lines += ["", f"Passes at {big['side']} px (ms/MP, GFLOP/s):", ""]
    lines += [f"- `{k}` {v:.0f} ms/MP" + (f", {big['passes_gflop_s'][k]:.2f} GFLOP/s" if k in big["passes_gflop_s"]
                                         else "") for k, v in big["passes_ms_per_mp"].items()]
    lines += ["", f"Compute bound (counted operations at the BLAS rate): {bound:.0f} ms/MP = {bound / menon:.1f}× "
              "Menon."]
    write_results(args.out, "ari_roofline", {"machine": mach, "menon_ms_per_mp": menon, "runs": runs,
                                             "bound_ms_per_mp": bound},
                  lines)


if __name__ == "__main__":
    main()
