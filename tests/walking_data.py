"""The walking trials the gait tests share (in the shared data, MUSDISC_SHARED_DATA): gait2392's
subject01 walk with its residual actuators, and the Grand Challenge patient (GC5). Paths only: a
test checks that the files it needs exist and skips with a reason otherwise."""

from __future__ import annotations

from musdisc.io import shared_data_dir

GAIT2392 = shared_data_dir() / "gait2392"
#: gait2392 subject01: model, IK motion, ExternalLoads, residual actuators (OpenSim's example)
MODEL, IK, GRF, ACT = (
    GAIT2392 / f
    for f in (
        "subject01_simbody.osim",
        "subject01_walk1_ik.mot",
        "subject01_walk1_grf.xml",
        "gait2392_SO_Residual_Actuators.xml",
    )
)
#: s, the window of OpenSim's static-optimisation example on that walk
WINDOW = (0.5, 1.6)
