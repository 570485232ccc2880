"""The hand-written colorimetry of the develop path against colour-science, its oracle."""

from __future__ import annotations

import numpy as np
import pytest

from rawfield._lazy import colour
from rawfield.isp import colorimetry as cm


@pytest.mark.parametrize("cct", [1700, 2000, 2856, 3500, 4500, 5003, 6504, 8000, 12000, 20000])
def test_robertson_cct_and_kang_locus_match_colour_science(cct):
    c = colour()
    xy = c.temperature.CCT_to_xy_Kang2002(cct)
    np.testing.assert_allclose(cm.cct_to_xy(cct), xy, atol=1e-12)
    ref = float(c.temperature.uv_to_CCT_Robertson1968(c.xy_to_UCS_uv(xy))[0])
    assert cm.xy_to_cct(xy) == pytest.approx(ref, rel=1e-9)


def test_robertson_off_the_locus(rng):
    c = colour()
    for xy in rng.uniform([0.28, 0.30], [0.42, 0.40], (20, 2)):
        ref = float(c.temperature.uv_to_CCT_Robertson1968(c.xy_to_UCS_uv(xy))[0])
        assert cm.xy_to_cct(xy) == pytest.approx(ref, rel=1e-9)


@pytest.mark.parametrize("transform", list(cm.CONE_SPACES))
def test_adaptation_matrices_match_colour_science(transform):
    src, dst = np.array([0.34567, 0.35850]), np.array([0.3127, 0.3290])
    ref = colour().adaptation.matrix_chromatic_adaptation_VonKries(cm.xy_to_xyz(src), cm.xy_to_xyz(dst),
                                                                     transform=transform)
    np.testing.assert_allclose(cm.adaptation_matrix(src, dst, transform), ref, atol=1e-12)


@pytest.mark.parametrize("space", list(cm.PRIMARIES))
def test_rgb_space_matrices_match_colour_science(space):
    cs = colour().RGB_COLOURSPACES[space]
    np.testing.assert_allclose(cm.rgb_to_xyz_matrix(space), cs.matrix_RGB_to_XYZ, atol=1e-12)
    np.testing.assert_allclose(cm.xyz_to_rgb_matrix(space), cs.matrix_XYZ_to_RGB, atol=1e-12)
    np.testing.assert_allclose(cm.whitepoint(space), cs.whitepoint, atol=1e-12)
