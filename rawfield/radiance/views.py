"""Views of a trained model: novel views (linear HDR + depth), re-exposure, thin-lens refocus.

Images are ``(3, H, W)`` linear (camera raw space of the training data), depth and coverage
``(H, W)``; EV is in stops (``reexpose``), a linear factor is a gain.

Re-exposure is exact in linear light and needs no re-render: ``img · 2^EV``. Refocus traces N
lens samples per pixel (concentric-disc stratified) through a thin lens of ``aperture_radius``
focused at ``focus_distance`` (metres/scene units along the optical axis) and averages them;
aperture 0 takes the pinhole path and costs nothing extra.
"""

from __future__ import annotations

import torch

from rawfield.radiance.cameras import Camera, concentric_disc, pixel_rays, thin_lens


@torch.no_grad()
def render_view(model, cam: Camera, *, aperture_radius: float = 0.0, focus_distance: float | None = None,
                lens_samples: int = 8, chunk: int = 8192, seed: int = 0) -> dict[str, torch.Tensor]:
    """Render camera ``cam`` → ``rgb (3, H, W)`` linear HDR, ``depth (H, W)`` (along the ray),
    ``acc (H, W)``; ``aperture_radius`` > 0 averages ``lens_samples`` thin-lens passes focused at
    ``focus_distance`` (scene units along the optical axis)."""
    model.eval()
    dev = next(model.parameters()).device  # rays, lens samples and sums all live on the model's device
    ys, xs = torch.meshgrid(torch.arange(cam.height, device=dev), torch.arange(cam.width, device=dev), indexing="ij")
    ys, xs = ys.reshape(-1), xs.reshape(-1)
    o, d = pixel_rays(cam, ys, xs)
    if aperture_radius > 0 and focus_distance is None:
        raise ValueError("refocus needs a focus distance (or use autofocus())")
    passes = 1 if aperture_radius == 0 else lens_samples
    if passes > 1:
        lens = concentric_disc(passes, torch.Generator(device=dev).manual_seed(seed), device=dev)
    else:
        lens = torch.zeros(1, 2, device=dev)
    acc_rgb = torch.zeros(o.shape[0], 3, device=dev)
    depth = torch.zeros(o.shape[0], device=dev)
    acc = torch.zeros(o.shape[0], device=dev)
    for k in range(passes):
        ok, dk = thin_lens(cam, o, d, aperture_radius, focus_distance or 1.0, lens[k].expand(o.shape[0], 2))
        for s in range(0, o.shape[0], chunk):
            out = model.render_rays(ok[s : s + chunk], dk[s : s + chunk])
            acc_rgb[s : s + chunk] += out["rgb"] / passes
            depth[s : s + chunk] += out["depth"] / passes
            acc[s : s + chunk] += out["acc"] / passes
    h, w = cam.height, cam.width
    return {"rgb": acc_rgb.T.reshape(3, h, w).contiguous().cpu(), "depth": depth.reshape(h, w).cpu(),
            "acc": acc.reshape(h, w).cpu()}


def aperture_radius(f_number: float, focal_length: float) -> float:
    """Thin-lens aperture radius ``f / (2N)`` in the units of ``focal_length`` (scene units)."""
    if f_number <= 0:
        raise ValueError("f-number must be > 0")
    return focal_length / (2.0 * f_number)


def reexpose(rgb: torch.Tensor, ev: float) -> torch.Tensor:
    """Linear re-exposure by ``ev`` stops: ``rgb · 2^ev`` (+1 EV doubles every value)."""
    return rgb * (2.0**ev)


def autofocus(depth: torch.Tensor, cam: Camera, pixel: tuple[int, int], window: int = 2) -> float:
    """Focus distance along the optical axis at pixel ``(x, y)``: median rendered depth in a small
    window, converted from ray length to z."""
    x, y = pixel
    patch = depth[max(y - window, 0) : y + window + 1, max(x - window, 0) : x + window + 1]
    o, d = pixel_rays(cam, torch.tensor([y], device=depth.device), torch.tensor([x], device=depth.device))
    fwd = torch.as_tensor(cam.c2w[:, 2], dtype=d.dtype, device=d.device)
    return float(patch.median()) * float(d[0] @ fwd)


def write_exr(path, rgb: torch.Tensor, depth: torch.Tensor | None = None):
    """Linear float EXR of ``rgb (3, H, W)`` in Rec.709/sRGB primaries (plus a Z channel from
    ``depth (H, W)``), atomic."""
    import numpy as np

    from rawfield.imageio import write_image

    img = rgb.permute(1, 2, 0).numpy().astype(np.float32)
    if depth is not None:
        img = np.concatenate([img, depth.numpy()[..., None].astype(np.float32)], -1)
    return write_image(path, img, attributes={"chromaticities": [0.64, 0.33, 0.3, 0.6, 0.15, 0.06, 0.3127, 0.329]})
