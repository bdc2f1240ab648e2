"""The in-memory description of a dataset: muscles made of attachment areas, bodies, landmarks.

Everything is SI: coordinates in metres, areas in m^2, volumes in m^3, stresses in Pa.
Readers (:mod:`musdisc.io`) convert from the file's units once, on input.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: The muscle tension of the chapter, 30 N/cm^2, in Pa.
DEFAULT_SIGMA_PA = 30.0e4
#: Optimal sarcomere length, metres (2.7 um).
OPTIMAL_SARCOMERE_LENGTH_M = 2.7e-6

SHAPES = ("point", "line1", "line2", "line3", "plane")


@dataclass(frozen=True)
class Area:
    """One (sub-)area of an attachment, or a via area.

    points : (n, 3) float64, metres, in the dataset frame (the reference pose).
    body : name of the body the area is fixed to.
    source : where the points came from ("file.nms: LC_SET_Ori_1_R_M081_Glut_Max"), for messages.
    shape : forced shape (one of SHAPES) or None for automatic classification.
    ordered : the points are ordered (a line digitised from one end; a plane's outline polygon).
    """

    name: str
    points: np.ndarray
    body: str
    source: str = ""
    shape: str | None = None
    ordered: bool = False


@dataclass(frozen=True)
class Muscle:
    """A muscle: origin and insertion areas (each one or more sub-areas), optional via areas.

    bundles : pairing of sub-areas as (origin index, insertion index, weight or None). None
        pairs k-th with k-th when the counts match, or every sub-area with the single one on the
        other side; weights default to the sub-areas' longest dimensions.
    pcsa_m2 : physiological cross-sectional area, m^2, if given directly.
    volume_m3, fibre_length_m, sarcomere_length_m : used for PCSA when pcsa_m2 is None:
        PCSA = volume / l_opt, l_opt = fibre length * 2.7 um / sarcomere length.
    sigma_Pa : muscle tension, Pa (default 30 N/cm^2).
    classify : per-muscle overrides of the classification thresholds (see musdisc.discretise.fit).
    """

    name: str
    origins: tuple[Area, ...]
    insertions: tuple[Area, ...]
    vias: tuple[Area, ...] = ()
    bundles: tuple[tuple[int, int, float | None], ...] | None = None
    pcsa_m2: float | None = None
    volume_m3: float | None = None
    fibre_length_m: float | None = None
    sarcomere_length_m: float | None = None
    sigma_Pa: float = DEFAULT_SIGMA_PA
    classify: dict[str, float] = field(default_factory=dict)
    notes: str = ""

    @property
    def optimal_fibre_length_m(self) -> float | None:
        if self.fibre_length_m is None:
            return None
        if self.sarcomere_length_m is None:
            return self.fibre_length_m
        return self.fibre_length_m * OPTIMAL_SARCOMERE_LENGTH_M / self.sarcomere_length_m

    @property
    def pcsa(self) -> float:
        """PCSA in m^2 (given, or volume / optimal fibre length)."""
        if self.pcsa_m2 is not None:
            return float(self.pcsa_m2)
        lopt = self.optimal_fibre_length_m
        if self.volume_m3 is None or lopt is None:
            from musdisc.errors import InputError

            raise InputError(
                f"muscle {self.name!r}: no PCSA; give pcsa_cm2 (or pcsa_m2), or volume and "
                "fibre_length (and sarcomere_length) in the manifest"
            )
        return float(self.volume_m3) / lopt

    @property
    def max_force_N(self) -> float:
        """PCSA * sigma, newtons: the force shared evenly by the lines of action."""
        return self.pcsa * self.sigma_Pa


@dataclass(frozen=True)
class Mesh:
    """A surface mesh. vertices : (n, 3) float64, metres; faces : (m, 3) int64."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    body: str = ""
    source: str = ""


@dataclass
class Dataset:
    """A whole dataset as read from a manifest or an NMSBuilder file."""

    name: str
    muscles: tuple[Muscle, ...]
    meshes: tuple[Mesh, ...] = ()
    landmarks: dict[str, np.ndarray] = field(default_factory=dict)
    #: points about which moments are also reported: name -> (body, (3,) metres)
    reference_points: dict[str, tuple[str, np.ndarray]] = field(default_factory=dict)
    provenance: str = ""
    licence: str = ""
    source: str = ""
    synthetic: bool = False
    #: closed-form generalised force vectors, for synthetic datasets (muscle -> dict)
    expected: dict[str, dict] = field(default_factory=dict)
    #: how the dataset's bodies move: the manifest's [kinematics] table (see musdisc.multibody.rom)
    kinematics: dict = field(default_factory=dict)
    #: the closed surface of each muscle whose manifest gives one (``volume_mesh``): muscle name ->
    #: Mesh in the dataset frame, metres (the routing's volume paths, musdisc.multibody.volume_paths)
    muscle_volumes: dict[str, Mesh] = field(default_factory=dict)

    def muscle(self, name: str) -> Muscle:
        for m in self.muscles:
            if m.name == name:
                return m
        from musdisc.errors import UnknownNameError

        names = ", ".join(m.name for m in self.muscles)
        raise UnknownNameError(f"dataset {self.name!r} has no muscle {name!r}; it has: {names}")
