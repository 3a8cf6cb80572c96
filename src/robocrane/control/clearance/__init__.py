"""Clearance of platform, payload and cables from the model's obstacles: the QP's
``clearance`` rows (:class:`ClearanceModel`, with its compiled kernels in
:mod:`robocrane.control.clearance.kernels`)."""

from robocrane.control.clearance.model import CABLE_RADIUS_M, CABLE_SPHERES, ClearanceModel

__all__ = ["CABLE_RADIUS_M", "CABLE_SPHERES", "ClearanceModel"]
