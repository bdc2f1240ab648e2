"""Types of the lazily imported public API (see __init__.py)."""

from musdisc.discretise.effect import effect as effect
from musdisc.discretise.effect import matrix_a as matrix_a
from musdisc.discretise.effect import rank as rank
from musdisc.discretise.effect import split as split
from musdisc.discretise.fit import classify as classify
from musdisc.discretise.fit import fit_area as fit_area
from musdisc.discretise.lines import build as build
from musdisc.discretise.lines import generate as generate
from musdisc.gait.pipeline import run_gait as run_gait
from musdisc.gait.pipeline import write_gait as write_gait
from musdisc.io import load_dataset as load_dataset
from musdisc.io.motion import read_motion as read_motion
from musdisc.io.osim.reader import read_osim as read_osim
from musdisc.model import Area as Area
from musdisc.model import Dataset as Dataset
from musdisc.model import Mesh as Mesh
from musdisc.model import Muscle as Muscle
from musdisc.multibody.export import build_osim as build_osim
from musdisc.multibody.kinematics import KinematicModel as KinematicModel
from musdisc.multibody.rom import link_dataset as link_dataset
from musdisc.report.convergence import write_report as write_report
from musdisc.report.gait import write_gait_report as write_gait_report
from musdisc.report.study import write_study_report as write_study_report
from musdisc.studies.chapter3 import run_dataset as run_dataset
from musdisc.studies.chapter4 import load_study as load_study
from musdisc.studies.chapter4 import run_study as run_study

__version__: str

__all__ = [
    "__version__",
    "Area",
    "Dataset",
    "KinematicModel",
    "Mesh",
    "Muscle",
    "build",
    "build_osim",
    "classify",
    "effect",
    "fit_area",
    "generate",
    "link_dataset",
    "load_dataset",
    "load_study",
    "matrix_a",
    "rank",
    "read_motion",
    "read_osim",
    "run_dataset",
    "run_gait",
    "run_study",
    "split",
    "write_gait",
    "write_gait_report",
    "write_report",
    "write_study_report",
]
