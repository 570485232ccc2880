"""The fused numba fast path equals the staged pipeline; the OCIO display views."""

from __future__ import annotations

import numpy as np
import pytest

from rawfield.capture import read_bayer_array, read_raw
from rawfield.errors import ConfigError, UnknownMethodError
from rawfield.isp import develop, get_preset, kernels
from rawfield.isp.display import apply_view, list_views

ACES = "ACES 2.0 - SDR 100 nits (Rec.709)"


@pytest.mark.parametrize("demosaic,jit", [("bilinear", True), ("menon2007", True), ("menon2007", False)])
@pytest.mark.parametrize("cfa", ["RGGB", "BGGR", "GRBG", "GBRG"])
@pytest.mark.parametrize("settings,tol", [({}, 1), ({"tonemap": "hable", "ev": 1.0}, 1), ({"ev": 2.5}, 1),
                                          ({"tonemap": "aces_narkowicz2015"}, 1), ({"bits": 16}, 8),
                                          ({"encoding": "linear", "bits": 32, "clip_highlights": False}, 1e-5)])
def test_fused_equals_staged(synthetic_dng, demosaic, jit, cfa, settings, tol):
    raw = read_raw(synthetic_dng(cfa, read_noise=1e-4, shot_noise=1e-4, ev=0.8))  # noisy, with clipped highlights
    assert bool(raw.saturated.any())
    staged = develop(raw, demosaic=demosaic, fast=False, **settings)
    fused = develop(raw, demosaic=demosaic, jit=jit, **settings)
    assert fused.dtype == staged.dtype and fused.shape == staged.shape
    diff = np.abs(fused.astype(np.float64) - staged.astype(np.float64))
    if demosaic == "menon2007" and fused.dtype == np.float32:
        # float32 sums in another order can flip a tied H/V decision: rare, and bounded
        assert (diff > tol).mean() < 1e-3 and diff.max() < 0.05
    else:
        assert diff.max() <= tol


@pytest.mark.parametrize("demosaic,jit", [("bilinear", True), ("menon2007", True), ("menon2007", False)])
@pytest.mark.parametrize("shape", [(2, 2), (3, 5), (7, 2), (4, 4), (5, 9), (33, 70)])
def test_fused_odd_and_tiny_sizes(shape, demosaic, jit, rng):
    raw = read_bayer_array(rng.integers(0, 4000, shape), cfa="GBRG", black=100, white=4095, wb=[2, 1, 1.5])
    a = develop(raw, demosaic=demosaic, encoding="linear", bits=32, fast=False)
    b = develop(raw, demosaic=demosaic, encoding="linear", bits=32, jit=jit)
    np.testing.assert_allclose(a, b, atol=1e-5)


@pytest.mark.parametrize("cfa", ["RGGB", "BGGR", "GRBG", "GBRG"])
@pytest.mark.parametrize("shape", [(6, 6), (64, 97), (101, 64)])
def test_numpy_menon_equals_numba_menon(cfa, shape, rng):
    """The numpy twin (lone small frames) against the numba passes, on noise (every decision exercised)."""
    from rawfield.isp.kernels.menon_np import menon_planes_np

    m = rng.uniform(0, 1, shape).astype(np.float32)
    a, b = np.stack(menon_planes_np(m, cfa)), np.stack(kernels.menon_planes(m, cfa))
    assert a.dtype == b.dtype == np.float32
    assert np.abs(a - b).max() < 1e-5


@pytest.mark.parametrize("threads", [2, 3])
def test_numpy_menon_bands_have_exact_seams(threads, rng):
    from rawfield.isp.kernels.menon_np import menon_planes_np

    m = rng.uniform(0, 1, (301, 97)).astype(np.float32)  # noise: any reach beyond the overlap would show
    whole = np.stack(menon_planes_np(m, "GRBG", threads=1))
    assert np.array_equal(whole, np.stack(menon_planes_np(m, "GRBG", threads=threads)))


def test_one_small_frame_takes_numpy_and_large_ones_numba(monkeypatch):
    import sys

    monkeypatch.delitem(sys.modules, "numba", raising=False)
    assert not kernels.use_jit(2_000_000) and kernels.use_jit(kernels.JIT_PIXELS + 1)
    monkeypatch.setitem(sys.modules, "numba", object())  # once loaded, numba is free
    assert kernels.use_jit(2_000_000)


@pytest.mark.parametrize("cfa", ["RGGB", "GRBG"])
@pytest.mark.parametrize("refining", [True, False])
def test_numba_menon_matches_torch_menon(shared, cfa, refining):
    """On the Lighthouse CFA (real detail): the numba passes equal the torch implementation."""
    import torch

    from rawfield.imageio import read_image
    from rawfield.isp.demosaic import menon2007

    cfa_img = read_image(shared("demosaic", "lighthouse", f"Lighthouse_CFA_{cfa}.exr"), float32=True)[0][..., 0]
    ref = menon2007(torch.from_numpy(np.ascontiguousarray(cfa_img))[None], cfa, refining=refining).numpy()
    ours = np.stack(kernels.menon_planes(cfa_img, cfa, refining))
    assert np.abs(ours - ref).max() < 1e-4


def test_fast_path_only_where_it_is_exact(synthetic_dng, monkeypatch):
    calls = []
    monkeypatch.setitem(kernels.KERNELS, "bilinear", lambda *a, **k: calls.append(1) or (_ for _ in ()).throw(
        AssertionError("fused path must not run")))
    raw = read_raw(synthetic_dng())
    develop(raw, demosaic="malvar2004")
    develop(raw, demosaic="bilinear", tonemap="agx")  # not per-channel: staged
    develop(raw, demosaic="bilinear", defects=True)
    assert calls == []
    with pytest.raises(AssertionError, match="must not run"):
        develop(raw, demosaic="bilinear")


def test_baked_view_matches_ocio(chart, rng):
    """The 65³ log-shaper LUT against OCIO's own processor, 8-bit codes: mean < 0.2, 99.9% ≤ 3."""
    hdr = np.exp2(rng.uniform(-10, 6, (200, 300, 3))).astype(np.float32)
    scene = np.concatenate([hdr.reshape(-1, 3), chart.permute(1, 2, 0).numpy().reshape(-1, 3)]).reshape(-1, 100, 3)
    for view in (ACES, "Un-tone-mapped"):
        baked = apply_view(scene, view).astype(int)
        exact = apply_view(scene, view, exact=True).astype(int)
        d = np.abs(baked - exact)
        assert d.mean() < 0.2 and np.percentile(d, 99.9) <= 3, (view, d.mean(), d.max())


def test_develop_with_view(synthetic_dng):
    raw = read_raw(synthetic_dng())
    out = develop(raw, view=ACES)
    assert out.dtype == np.uint8 and out.shape == (120, 180, 3)
    exact = develop(raw, view=ACES, view_exact=True)
    assert np.abs(out.astype(int) - exact.astype(int)).mean() < 0.5
    # the view's greys stay grey
    g = out[100:110, 5:60].reshape(-1, 3).astype(int)
    assert np.abs(g[:, 0] - g[:, 1]).max() <= 2 and np.abs(g[:, 2] - g[:, 1]).max() <= 2


def test_view_errors():
    assert ACES in list_views()
    with pytest.raises(UnknownMethodError, match="Un-tone-mapped"):
        get_preset("default").replace(view="Filmic")
    with pytest.raises(ConfigError, match="tone curve"):
        get_preset("default").replace(view=ACES, tonemap="agx")


# -- ari2017 in numba ------------------------------------------------------------------------------
def _detailed_scene(h: int, w: int, seed: int = 0):
    """Linear RGB ``(3, H, W)`` in [0.05, 0.85]: smooth colour fields, fine stripes and an edge — every
    ARI pass at work, and no clipping (where the iterations amplify rounding: see test_fused_ari_equals_staged)."""
    import torch

    g = torch.Generator().manual_seed(seed)
    low = torch.nn.functional.interpolate(torch.rand(1, 3, h // 8, w // 8, generator=g, dtype=torch.float64),
                                          size=(h, w), mode="bicubic", align_corners=False)[0]
    yy, xx = torch.meshgrid(torch.arange(h, dtype=torch.float64), torch.arange(w, dtype=torch.float64),
                            indexing="ij")
    stripes = 0.5 + 0.5 * torch.sin(xx * 1.3 + yy * 0.4)
    edge = (xx > w * 0.6).double()
    img = 0.45 * low.clamp(0, 1) + 0.25 * stripes * torch.tensor([1.0, 0.7, 0.4], dtype=torch.float64)[:, None, None]
    return (0.05 + img + 0.1 * edge).clamp(0.05, 0.85)


@pytest.mark.parametrize("cfa", ["RGGB", "BGGR", "GRBG", "GBRG"])
@pytest.mark.parametrize("shape,tile,margin", [((64, 97), 0, 64), ((101, 64), 0, 64),
                                               pytest.param((90, 130), 32, 16, marks=pytest.mark.slow)])
def test_numba_ari_matches_torch_ari(cfa, shape, tile, margin):
    """The numba port equals the differentiable torch ``ari2017`` to 1e-5 of white (float64 in another
    summation order: ~1e-12 after one guided filter; the iterations, each guided by the last, carry it
    to ~1e-6 on the fine stripes here): every pass, odd sizes, every CFA phase, the same tiles."""
    from rawfield.isp import mosaic
    from rawfield.isp.demosaic_residual import ari2017

    m = mosaic(_detailed_scene(*shape), cfa)
    ref = ari2017(m, cfa, tile=tile, margin=margin).numpy()
    ours = kernels.ari_planes(m[0].numpy(), cfa, tile=tile, margin=margin)
    assert ours.shape == ref.shape == (3, *shape)
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-5)
    assert np.median(np.abs(ours - ref)) < 1e-12
    three = kernels.ari_planes(m[0].numpy(), cfa, iterations=3, tile=tile, margin=margin)
    np.testing.assert_allclose(three, ari2017(m, cfa, iterations=3, tile=tile, margin=margin).numpy(), atol=1e-5)
    assert np.abs(three - ours).max() > 1e-4  # the iteration count reaches the kernel
    with pytest.raises(ValueError, match="iterations"):
        kernels.ari_planes(m[0].numpy(), cfa, iterations=0)


@pytest.mark.parametrize("cfa", ["RGGB", "GBRG"])
@pytest.mark.parametrize("settings,tol", [({}, 1), ({"bits": 16}, 8), ({"encoding": "linear", "bits": 32}, 1e-5)])
def test_fused_ari_equals_staged(tmp_path, cfa, settings, tol):
    """``develop --demosaic ari2017`` takes the fused numba path and equals the staged torch pipeline
    (an unclipped capture: on clipped highlights the guided filter extrapolates and the 11 iterations
    amplify rounding — there the two differ on a few % of pixels by up to ~0.2 of white, neither
    more right; measured on the reference chart)."""
    from rawfield.sim.charts import write_synthetic_dng

    raw = read_raw(write_synthetic_dng(tmp_path / "d.dng", _detailed_scene(72, 96).float(), cfa=cfa,
                                       read_noise=1e-5, shot_noise=1e-5, ev=-1.0))
    assert not bool(raw.saturated.any())
    assert kernels.can_fuse(get_preset("default").replace(demosaic="ari2017", **settings))
    staged = develop(raw, demosaic="ari2017", fast=False, **settings)
    fused = develop(raw, demosaic="ari2017", **settings)
    assert fused.dtype == staged.dtype and fused.shape == staged.shape
    assert np.abs(fused.astype(np.float64) - staged.astype(np.float64)).max() <= tol


@pytest.mark.parametrize("shape", [(2, 2), (3, 5), (7, 2), (5, 9), (8, 8), (9, 11), (33, 70)])
def test_fused_ari_odd_and_tiny_sizes(shape, rng):
    """Mosaics under 8 px a side go to torch (its repeated mirror borders); from 8 px, numba."""
    raw = read_bayer_array(rng.integers(200, 3000, shape), cfa="GBRG", black=100, white=4095, wb=[1.2, 1, 1.3])
    a = develop(raw, demosaic="ari2017", encoding="linear", bits=32, fast=False)
    b = develop(raw, demosaic="ari2017", encoding="linear", bits=32)
    np.testing.assert_allclose(a, b, atol=1e-5)


@pytest.mark.parametrize("shape", [(70, 90), (40, 33)])
def test_local_tone_pass_numba_equals_numpy(shape, rng):
    """The default look's second pass (:func:`rawfield.isp.kernels.local.local_encode`) in numba and in numpy:
    the same 8-bit image within one code value, on a frame with highlights 3 stops over white."""
    from rawfield.isp.kernels.local import local_encode

    h, w = shape
    sky = np.linspace(2.0, 8.0, w)[None, :, None] * (1 + 0.2 * rng.standard_normal((h, w, 1)))
    lin = (np.clip(sky, 0.01, None) * np.array([0.7, 0.85, 1.0])).astype(np.float32)
    lin[h // 2:] *= 0.02
    a, b = local_encode(lin, "srgb", 8, jit=True), local_encode(lin, "srgb", 8, jit=False)
    assert a.dtype == b.dtype == np.uint8 and a.max() < 255
    assert np.abs(a.astype(int) - b.astype(int)).max() <= 1


def test_a_numba_kernel_keeps_the_thread_count_given_to_torch():
    """numba's OpenMP pool (the libgomp torch loaded) would set the process's OpenMP thread count to numba's when it
    starts: a process that gave torch one thread (a test worker) then ran torch on two, its idle pool thread spinning
    against the other worker. A cold process: torch on 1 thread, a parallel kernel run, still 1."""
    import subprocess
    import sys

    code = ("import torch; torch.set_num_threads(1)\n"
            "from rawfield.isp.merge.warp import resample_planes\n"
            "resample_planes(torch.rand(64, 64), torch.full((2, 32, 32), 0.3), 'RGGB', jit=True)\n"
            "print(torch.get_num_threads())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split()[-1] == "1", out.stdout
