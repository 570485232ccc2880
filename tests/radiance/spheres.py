"""The analytic spheres scene of the radiance tests (now in :mod:`rawfield.sim.scenes`, where the
surface benchmark uses it too)."""

from rawfield.sim.scenes import Spheres, orbit_cameras

__all__ = ["Spheres", "orbit_cameras"]
