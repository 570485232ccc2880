"""Hard cases for every ISP stage: zeros, saturation, below black, 1e-8…1e4 HDR, NaN/inf,
2x2 and odd sizes, half precision — no NaN out, finite gradients, a clear error for bad values."""

from __future__ import annotations

import math
from functools import partial

import pytest
import torch

from rawfield.errors import InvalidInputError
from rawfield.isp import (
    DEMOSAIC_METHODS,
    ENCODINGS,
    TONEMAPS,
    Pipeline,
    apply_matrix,
    apply_white_balance,
    demosaic,
    encode,
    exposure,
    lens_shading,
    levels,
    repair_defects,
    tonemap,
)

# stage name → (function of a tensor, input channels)
STAGES = {
    "levels": (lambda x: levels(x, 0.05, 0.95), 1),
    "defects": (repair_defects, 1),
    "shading": (lambda x: lens_shading(x, torch.ones(4, 3, 3) * 1.5), 1),
    "white_balance": (lambda x: apply_white_balance(x, [2.0, 1.0, 1.5], "RGGB"), 1),
    **{f"demosaic_{m}": (partial(demosaic, cfa="RGGB", method=m), 1) for m in DEMOSAIC_METHODS},
    "matrix": (lambda x: apply_matrix(x, torch.tensor([[1.6, -0.5, -0.1], [-0.2, 1.5, -0.3], [0.0, -0.4, 1.4]])), 3),
    "exposure": (lambda x: exposure(x, 3.0), 3),
    **{f"tonemap_{t}": (partial(tonemap, method=t), 3) for t in TONEMAPS},
    **{f"encode_{e}": (partial(encode, encoding=e), 3) for e in ENCODINGS},
    "pipeline": (lambda x: Pipeline(tonemap="agx").render(x, "GRBG", [2.0, 1.0, 1.5], torch.eye(3), 0.5), 1),
}


def cases(c: int) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    base = torch.rand(c, 6, 7, generator=g)
    hdr = torch.logspace(-8, 4, c * 6 * 7).reshape(c, 6, 7)
    return {
        "zeros": torch.zeros(c, 6, 7),
        "saturated": torch.ones(c, 6, 7),
        "below_black": -0.3 * base,
        "hdr": hdr,
        "tiny_2x2": torch.rand(c, 2, 2, generator=g),
        "odd_3x5": torch.rand(c, 3, 5, generator=g),
        "single_1x1": torch.rand(c, 1, 1, generator=g),
        "batch": torch.rand(2, 2, c, 5, 4, generator=g),
    }


@pytest.mark.parametrize("stage", list(STAGES))
@pytest.mark.parametrize("case", list(cases(1)))
def test_finite_values_and_gradients(stage, case):
    fn, c = STAGES[stage]
    x = cases(c)[case].double().requires_grad_()
    out = fn(x)
    assert bool(torch.isfinite(out).all()), f"{stage} on {case} gave non-finite values"
    out.sum().backward()
    assert x.grad is not None and bool(torch.isfinite(x.grad).all()), f"{stage} on {case}: non-finite gradient"


@pytest.mark.parametrize("stage", list(STAGES))
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_nan_and_inf_raise_a_clear_error(stage, bad):
    fn, c = STAGES[stage]
    x = torch.rand(c, 4, 4)
    x[0, 1, 2] = bad
    with pytest.raises(InvalidInputError, match="NaN or inf"):
        fn(x)


@pytest.mark.parametrize("stage", list(STAGES))
@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16])
def test_half_precision_inputs(stage, dtype):
    fn, c = STAGES[stage]
    x = (torch.rand(c, 8, 8) * 4).to(dtype)
    out = fn(x)
    assert bool(torch.isfinite(out.float()).all())
    ref = fn(x.float())
    torch.testing.assert_close(out.float(), ref.float(), atol=0.05, rtol=0.05)


def test_white_level_at_black_is_guarded():
    out = levels(torch.full((1, 4, 4), 100.0), 100.0, 100.0)
    assert bool(torch.isfinite(out).all())


def test_hdr_extremes_in_tonemaps_and_encodings():
    x = torch.tensor([0.0, 1e-8, 1.0, 1e4, 1e30]).reshape(1, 1, 5).expand(3, 1, 5).contiguous()
    for t in TONEMAPS:
        y = tonemap(x, t)
        assert bool(torch.isfinite(y).all()) and float(y.min()) >= 0
    for e in ENCODINGS:
        assert bool(torch.isfinite(encode(x.clamp(max=1e4), e)).all())


@pytest.mark.parametrize("warp", ["demosaic", "planes"])
def test_burst_merge_of_a_black_noiseless_burst_stays_finite(warp):
    """A zero noise model on black tiles (σ² = 0, |D|² = 0) must not divide 0 by 0 in the Wiener weights."""
    from rawfield.isp.merge import merge_burst

    merged = merge_burst(torch.zeros(4, 64, 64), shot=torch.zeros(4), read=torch.zeros(4), cfa="RGGB", warp=warp)[0]
    assert bool(torch.isfinite(merged).all()) and float(merged.abs().max()) == 0.0


@pytest.mark.parametrize("case", ["zeros", "saturated", "below_black", "hdr", "clipped_texture"])
def test_numba_ari_hard_mosaics(case):
    """The fused ARI kernel (:mod:`rawfield.isp.kernels.ari`, mosaics ≥ 8 px) on all-black, saturated,
    below-black and 1e-8…1e4 HDR mosaics and on texture against clipped highlights: finite values,
    flat mosaics stay flat, and it agrees with the torch ``ari2017`` (to 1e-4 of the peak: measured 8e-6 on the
    clipped texture, where the iterations amplify rounding; ≤ 3e-9 elsewhere)."""
    import numpy as np

    from rawfield.isp.demosaic_residual import ari2017
    from rawfield.isp.kernels import ari_planes

    g = np.random.default_rng(0)
    m = {"zeros": np.zeros((16, 20)), "saturated": np.ones((16, 20)), "below_black": np.full((16, 20), -0.2),
         "hdr": np.logspace(-8, 4, 16 * 20).reshape(16, 20),
         "clipped_texture": np.minimum(g.uniform(0, 1.6, (24, 30)), 1.0)}[case]
    out = ari_planes(m, "GRBG")
    assert np.isfinite(out).all()
    if case in ("zeros", "saturated", "below_black"):
        np.testing.assert_allclose(out, m[0, 0], atol=1e-9)
    ref = ari2017(torch.from_numpy(m)[None], "GRBG").numpy()
    scale = np.abs(m).max()
    assert np.median(np.abs(out - ref)) <= 1e-9 * scale and np.abs(out - ref).max() <= 1e-4 * scale
