"""Device-generic training and rendering, checked on CPU, and torch.distributed equivalence (gloo).

The device-mistake test makes ``meta`` the default device: any tensor that the trainer, the model,
the sampler or the renderer creates without naming the model's device lands on ``meta`` and the
first operation that mixes it with the model's tensors fails — the same mistake that stops a run
on the first CUDA machine.
"""

from __future__ import annotations

import os
import sys

import pytest
import torch

from rawfield.radiance import RayBatchSource, Trainer, get_preset, render_view
from rawfield.radiance.train import resolve_device

sys.path.insert(0, os.path.dirname(__file__))
from spheres import Spheres, orbit_cameras  # noqa: E402

from rawfield.sim.scenes import render_truth  # noqa: E402

SCENE = Spheres()
DEVICE = os.environ.get("RAWFIELD_TEST_DEVICE", "cpu")  # benchmarks/gpu_check.sh sets cuda
CFG = dict(steps=40, batch_rays=128, coarse_samples=16, grid_resolution=16, occupancy_warmup=4, occupancy_every=4,
           occupancy_resolution=16, shrink_step=20, target_samples=1024, background=0.05)


def _rays(n: int = 4, size: int = 12, cfa: str | None = "RGGB") -> RayBatchSource:
    cams = orbit_cameras(n, size=size, cfa=cfa)
    return RayBatchSource.from_frames(cams, [render_truth(SCENE, c)[0] for c in cams])


def test_training_rendering_and_resume_create_every_tensor_on_the_models_device(tmp_path):
    rays = _rays()
    cam = orbit_cameras(1, size=8, cfa=None)[0]
    cfg = get_preset("fast").replace(**CFG, distortion_weight=0.01)  # the distortion loss's path too
    aabb = SCENE.aabb
    with torch.device("meta"):  # a tensor made without device= would land here and fail below
        tr = Trainer(cfg, rays, aabb, device=DEVICE)
        hist = tr.train(25, progress=False, checkpoint=tmp_path / "ck.pt")  # across occupancy updates and shrink
        out = render_view(tr.model, cam, aperture_radius=0.1, focus_distance=3.0, lens_samples=2)
        again = Trainer(cfg, rays, aabb, device=DEVICE)
        again.load(tmp_path / "ck.pt")
    assert len(hist) == 25 and all(torch.isfinite(torch.tensor([h["loss"], h["psnr"]])).all() for h in hist)
    assert out["rgb"].device.type == "cpu" and out["rgb"].shape == (3, 8, 8)
    assert again.model.grid.occupied.device.type == torch.device(DEVICE).type and again.step == 25
    torch.testing.assert_close(again.model.grid.density, tr.model.grid.density)  # the grid is in the checkpoint


def test_device_names():
    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    from rawfield.errors import InvalidInputError

    if not torch.cuda.is_available():
        with pytest.raises(InvalidInputError, match="not available"):
            resolve_device("cuda:3")
    with pytest.raises(InvalidInputError, match="unknown device"):
        resolve_device("tpu9")


def test_psnr_is_over_the_observed_channels_only():
    """A prediction exact on the measured Bayer channel scores the same whatever the unmeasured
    channels hold (the old figure averaged them in, clamped, and read ~5 dB high); the value is the
    hand-computed PSNR of the measured samples."""
    from rawfield.radiance.losses import observed_psnr

    g = torch.Generator().manual_seed(0)
    tgt = torch.rand(64, 3, generator=g) * 1.5  # HDR targets: no clamping at 1
    mask = torch.zeros(64, 3)
    mask[torch.arange(64), torch.randint(0, 3, (64,), generator=g)] = 1.0
    pred = tgt + 0.01 * torch.randn(64, 3, generator=g) * mask
    a = observed_psnr(pred, tgt, mask)
    b = observed_psnr(pred + 5.0 * (1 - mask), tgt, mask)  # garbage where nothing was measured
    err = (pred - tgt)[mask.bool()]
    assert float(a) == pytest.approx(-10 * torch.log10((err**2).mean()).item(), rel=1e-5)
    assert float(a) == float(b)
    rays = _rays(2, 8)
    tr = Trainer(get_preset("fast").replace(**CFG), rays, SCENE.aabb, device="cpu")
    assert tr.train_step()["psnr"].dim() == 0  # a device tensor: read by the host at the log cadence


def _rank(rank: int, world: int, init: str, rays: RayBatchSource, cfg, out: str) -> None:
    import torch.distributed as dist

    null = os.open(os.devnull, os.O_WRONLY)  # the parent's captured pipes are not the child's to write
    os.dup2(null, 1)
    os.dup2(null, 2)
    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=init, rank=rank, world_size=world)
    try:
        tr = Trainer(cfg, rays, SCENE.aabb, device="cpu")
        tr.train(progress=False)
        if rank == 0:
            torch.save(tr.model.state_dict(), out)
        dist.barrier()  # no rank leaves while another still talks to it
    finally:
        dist.destroy_process_group()


@pytest.mark.slow
def test_two_gloo_ranks_give_the_parameters_of_one(tmp_path):
    """2 ranks × B/2 rays (same global batch, gradients averaged by all_reduce) = 1 rank × B rays,
    across occupancy updates and the box shrink, to float tolerance after a few steps (Adam with
    eps 1e-15 amplifies summation-order differences of near-zero gradients, so the runs drift apart
    slowly: ~6e-5 after 8 steps, 2e-4 after 24). A half batch on one rank lands far away."""
    import torch.multiprocessing as mp

    rays = _rays()
    cfg = get_preset("fast").replace(**{**CFG, "steps": 8, "shrink_step": 5, "occupancy_warmup": 2,
                                        "occupancy_every": 2})
    torch.set_num_threads(1)
    single = Trainer(cfg, rays, SCENE.aabb, device="cpu")
    single.train(progress=False)
    out = str(tmp_path / "rank0.pt")
    mp.spawn(_rank, args=(2, f"file://{tmp_path / 'rendezvous'}", rays, cfg, out), nprocs=2, join=True)
    multi = torch.load(out, weights_only=False)
    near = 0.0
    for name, a in single.model.state_dict().items():
        if a.dtype == torch.bool or name.endswith("box"):
            assert torch.equal(multi[name], a), name  # the same occupied cells and shrunk box
        else:
            torch.testing.assert_close(multi[name], a, rtol=1e-3, atol=2e-4, msg=name)
            near = max(near, float((multi[name] - a).abs().max()))
    half = Trainer(cfg.replace(batch_rays=cfg.batch_rays // 2, target_samples=cfg.target_samples // 2), rays,
                   SCENE.aabb, device="cpu")
    half.train(progress=False)
    far = max(float((half.model.state_dict()[k] - v).abs().max()) for k, v in single.model.state_dict().items()
              if v.dtype != torch.bool and half.model.state_dict()[k].shape == v.shape)
    assert far > 20 * near, (far, near)


def test_sdf_training_with_cues_under_neus_creates_every_tensor_on_the_models_device():
    """The NeuS path (an SDF field given metric cues: endpoint queries, the point term, the eikonal term) and
    a render, with no tensor made off the model's device."""
    from rawfield.radiance.cues import DepthCues

    rays = _rays(cfa=None)
    cam = orbit_cameras(1, size=8, cfa=None)[0]
    dirs = torch.nn.functional.normalize(torch.randn(16, 3, generator=torch.Generator().manual_seed(0)), dim=-1)
    cues = DepthCues(-3.0 * dirs, dirs, torch.full((16,), 2.5), torch.ones(16), metric=True)
    cfg = get_preset("sdf").replace(steps=4, batch_rays=64, coarse_samples=8, fine_samples=8, eikonal_points=64,
                                    depth_batch=16, background=0.05)
    aabb = SCENE.aabb
    with torch.device("meta"):  # a tensor made without device= would land here and fail
        tr = Trainer(cfg, rays, aabb, device=DEVICE, cues=cues)
        hist = tr.train(4, progress=False)
        out = render_view(tr.model, cam)
    assert tr.model.cfg.sdf_render == "neus"
    assert all(torch.isfinite(torch.tensor([h["loss"], h["psnr"]])).all() for h in hist)
    assert out["rgb"].device.type == "cpu" and out["rgb"].shape == (3, 8, 8)


@pytest.mark.parametrize("preset", ["unbounded", "fast"])
def test_density_training_with_metric_cues_creates_every_tensor_on_the_models_device(preset):
    """A density field given metric cues (the rendered-depth and termination terms, ``depth_loss``
    ``termination``), with no tensor made off the model's device."""
    from rawfield.radiance.cues import DepthCues

    rays = _rays(cfa=None)
    dirs = torch.nn.functional.normalize(torch.randn(16, 3, generator=torch.Generator().manual_seed(0)), dim=-1)
    cues = DepthCues(-3.0 * dirs, dirs, torch.full((16,), 2.5), torch.ones(16), metric=True)
    cfg = get_preset(preset).replace(**{**CFG, "steps": 4}, depth_batch=16)
    assert cfg.depth_loss == "termination"
    aabb = SCENE.aabb  # made before the guard, as the scene's own tensor
    with torch.device("meta"):  # a tensor made without device= would land here and fail
        tr = Trainer(cfg, rays, aabb, device=DEVICE, cues=cues)
        hist = tr.train(4, progress=False)
    assert all(torch.isfinite(torch.tensor([h["loss"], h["psnr"]])).all() for h in hist)


def test_nll_training_creates_every_tensor_on_the_models_device():
    """The noise-aware loss's path: per-frame noise tables, their per-ray gather and the reference
    variance that scales the NLL (``RadianceConfig.nll_scale``), computed on the rays' device."""
    from rawfield.isp.noise import NoiseModel

    rays = _rays()
    noise = NoiseModel(shot=[1e-3] * 3, read=[1e-5] * 3)
    cfg = get_preset("fast").replace(**CFG, loss="nll")
    aabb = SCENE.aabb
    with torch.device("meta"):  # a tensor made without device= would land here and fail
        tr = Trainer(cfg, rays, aabb, noise=noise, device=DEVICE)
        hist = tr.train(10, progress=False)
    assert 0 < tr.data_scale < 1e-2  # the median of 1e-3·y + 1e-5 over the frames (y ≤ 1)
    assert all(torch.isfinite(torch.tensor([h["loss"], h["psnr"]])).all() for h in hist)
