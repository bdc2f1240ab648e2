"""Type stubs of the compiled core (rust/musdisc-py). All arrays float64, SI units."""

from typing import Any

import numpy as np
import numpy.typing as npt

__version__: str

Array = npt.NDArray[np.float64]
AreaArg = tuple[Array, str | None, bool]  # points (n, 3) m, shape or None, ordered
ViaArg = tuple[Array, str | None, bool, str]  # ... and body: "origin" | "insertion"

def fit_point(points: Array) -> dict[str, Any]:
    """Centroid of points (n, 3) m: centroid (3,), rms, max_residual, extents."""

def fit_line(points: Array, order: int, ordered: bool = False) -> dict[str, Any]:
    """Polynomial line: coeffs (order+1, 3), arc_length, t (n,), curve (65, 3), rms, max_residual."""

def fit_plane(points: Array, outline: bool = False) -> dict[str, Any]:
    """Plane: normal, u_axis, v_axis, polygon (q, 3), polygon_uv (q, 2), area m^2, extents, rms."""

def classify(
    points: Array, ordered: bool = False, thresholds: dict[str, float] | None = None
) -> dict[str, Any]:
    """shape ('point'|'line1'|'line2'|'line3'|'plane'), extents (3,), aspect, line_rms (3,)."""

def sweep(
    muscles: list[Muscle],
    forces: Array,
    ns: list[int],
    poses: Array | None = None,
    scheme: str = "equal-area",
) -> Array:
    """Y of every muscle x n x pose: (m, len(ns), p, 12); NaN where n is not admissible."""

class Muscle:
    """An immutable fitted muscle. Poses are (p, 4, 4) rigid transforms of the insertion body."""

    def __init__(
        self,
        origins: list[AreaArg],
        insertions: list[AreaArg],
        vias: list[ViaArg] = ...,
        bundles: list[tuple[int, int, float | None]] | None = None,
        thresholds: dict[str, float] | None = None,
    ) -> None: ...
    @property
    def origin_centroid(self) -> Array: ...
    @property
    def insertion_centroid(self) -> Array: ...
    @property
    def longest(self) -> float:
        """Longest attachment dimension, m (sum of sub-area extents, the longer side)."""
    @property
    def fits(self) -> list[dict[str, Any]]: ...
    @property
    def bundles(self) -> list[tuple[int, int, float]]: ...
    def admissible(self, n: int, scheme: str = "equal-area") -> bool: ...
    def next_admissible(self, n: int, scheme: str = "equal-area") -> int: ...
    def allocation(self, n: int, scheme: str = "equal-area") -> list[int]: ...
    def lines(self, n: int, scheme: str = "equal-area") -> Array:
        """(n, path_len, 3) m: origin, vias, insertion."""
    def effect(
        self,
        n: int,
        force: float,
        scheme: str = "equal-area",
        poses: Array | None = None,
        refs: Array | None = None,
        ref_bodies: list[str] | None = None,
    ) -> Array:
        """(p, 12 + 6k): F_o, M_o, F_i, M_i (N, N m), then per ref the two bones' moments."""
    def line_shares(self, n: int, scheme: str = "equal-area") -> Array:
        """(n,) force of each line as a multiple of F / n (bundle shares)."""
    def matrix_a(self, n: int, scheme: str = "equal-area") -> Array:
        """(12, n) unit wrenches."""
    def rank(self, n: int, scheme: str = "equal-area", rtol: float = 1e-8) -> tuple[int, list[float]]: ...
    def min_lines(
        self, scheme: str = "equal-area", n_rank: int | None = None, rtol: float = 1e-8
    ) -> tuple[int, int]:
        """(rank of A, smallest admissible n reaching it)."""
    def convergence(
        self,
        force: float,
        poses: Array | None = None,
        refs: Array | None = None,
        ref_bodies: list[str] | None = None,
        densities: Array | None = None,
        large_density: float = 1.0,
        tolerance: float = 0.05,
        scheme: str = "equal-area",
        rank_rtol: float = 1e-8,
        about_refs: bool = False,
    ) -> list[dict[str, Any]]:
        """One dict per pose: n_large, y_large, n_reduced, y_reduced, rank, singular_values,
        density, n, y (rows, 12+6k), rel_err, judged, density_converged, n_converged, errors.
        about_refs: judge on the moments about refs (joint centres) instead of the attachment
        centroids; needs refs (ParameterError otherwise)."""

class Kinematics:
    """An immutable OpenSim-like model (from the JSON of musdisc.io.osim.reader.read_osim). Poses q are
    (p, n_coordinates) radians / metres; every batch call releases the GIL."""

    def __init__(self, model_json: str) -> None: ...
    @property
    def coordinate_names(self) -> list[str]: ...
    @property
    def body_names(self) -> list[str]: ...
    @property
    def muscle_names(self) -> list[str]: ...
    @property
    def default_pose(self) -> Array:
        """(n_coordinates,) the coordinates' default values."""
    def spanned(self, muscle: int) -> list[int]:
        """Coordinate indices whose value changes muscle ``muscle``'s length."""
    def body_transforms(self, poses: Array) -> Array:
        """(p, n_bodies, 4, 4) body frames in ground."""
    def lengths_and_moment_arms(self, poses: Array, threads: int | None = None) -> tuple[Array, Array]:
        """(lengths (p, n_muscles) m, moment arms (p, n_muscles, n_coordinates) m = -dL/dq), on
        ``threads`` threads (default: all)."""
    def lengths_and_spanned_moment_arms(
        self, poses: Array, threads: int | None = None
    ) -> tuple[Array, Array]:
        """(lengths (p, n_muscles) m, moment arms (p, n_pairs) m of the spanned pairs only, in the
        order of ``spanned_pairs``), on ``threads`` threads (default: all)."""
    @property
    def spanned_pairs(self) -> tuple[list[int], list[int]]:
        """The (muscle, coordinate) index of every spanned pair, muscle by muscle: two lists."""
    def couple(self, poses: Array) -> Array:
        """(p, n_coordinates) poses with each coupler's dependent coordinate set from its
        independent one."""
    def couple_states(self, q: Array, qd: Array, qdd: Array) -> tuple[Array, Array, Array]:
        """(q, qd, qdd) (p, n_coordinates) with each coupler's dependent coordinate, speed and
        acceleration following its independent one (the second derivative of the coupler's
        function included)."""
    def path_points(self, muscle: int, q: list[float]) -> tuple[list[int], Array]:
        """The current path of ``muscle`` at pose q (n_coordinates,): each point's body and the
        points in ground ((k, 3) m), wrap tangent points included, couplers applied."""
    def inverse_dynamics(
        self,
        q: Array,
        qd: Array,
        qdd: Array,
        loads: Array | None = None,
        load_bodies: list[int] | None = None,
    ) -> Array:
        """(p, n_coordinates) generalised forces, N m or N; loads (p, k, 9): force N, point m,
        torque N m in ground on bodies load_bodies (k,)."""
    def static_optimization(
        self,
        q: Array,
        qd: Array,
        qdd: Array,
        actuators_json: str,
        rows: list[int],
        loads: Array | None = None,
        load_bodies: list[int] | None = None,
        muscle_lower: list[float] | None = None,
        muscle_upper: list[float] | None = None,
        tau: Array | None = None,
        muscle_strength: Array | None = None,
        physiology_json: str | None = None,
    ) -> dict[str, Any]:
        """min sum a^2 (ideal force generators, or muscle forces a x strength: muscle_strength (p,
        m) N per frame, or from the muscles' rigid-tendon physiology of physiology_json
        (MusclePhysiology.core_json) at each frame) matching the generalised force of ``rows``
        (the model's inverse dynamics, or ``tau`` (p, n_coordinates) when given): controls (p, m +
        k), forces (p, m + k) N or N m, strength (p, m) N, tau, status (p,) str, residual (p,)
        N m, iterations (p,)."""
    def static_optimization_problems(
        self,
        q: Array,
        qd: Array,
        qdd: Array,
        actuators_json: str,
        rows: list[int],
        loads: Array | None = None,
        load_bodies: list[int] | None = None,
        muscle_lower: list[float] | None = None,
        muscle_upper: list[float] | None = None,
        tau: Array | None = None,
        muscle_strength: Array | None = None,
        physiology_json: str | None = None,
    ) -> dict[str, Any]:
        """The problems static_optimization solves (same arguments), per frame: matrix (p,
        len(rows), m + k), rhs (p, len(rows)), lower and upper (m + k,): min sum a^2 s.t. matrix a =
        rhs, lower <= a <= upper."""
    def joint_reactions(
        self,
        q: Array,
        qd: Array,
        qdd: Array,
        joints: list[int],
        muscle_forces: Array,
        actuators_json: str,
        actuator_forces: Array,
        loads: Array | None = None,
        load_bodies: list[int] | None = None,
    ) -> Array:
        """(p, len(joints), 6): force N and moment N m on each joint's child at the joint frame's
        origin in the child, in ground."""

def qp_min_norm(a: Array, tau: Array, lb: Array, ub: Array) -> tuple[Array, str, float, int]:
    """min sum x^2 s.t. a x = tau, lb <= x <= ub; a (m, n): (x (n,), status, residual, iterations)."""

def qp_min_norm_dual(
    a: Array, tau: Array, lb: Array, ub: Array, warm: Array | None = None
) -> tuple[Array, str, float, int, Array]:
    """As qp_min_norm, warm-started from the dual variables ``warm`` (m,) of a previous solution
    (500 iterations at most, as static optimisation): (x, status, residual, iterations, dual (m,))."""

def path_points_many(
    kinematics: Kinematics, muscles: list[int], poses: Array
) -> tuple[npt.NDArray[np.int64], Array, npt.NDArray[np.int64]]:
    """The paths of model muscles ``muscles`` at every pose of ``poses`` (p, n_coordinates), as
    ``Kinematics.path_points`` gives each: (bodies (N,) int64, points (N, 3) m in ground, offsets
    (p * len(muscles) + 1,) int64), muscle ``muscles[j]`` at pose i being rows
    ``offsets[i * len(muscles) + j]`` to ``offsets[i * len(muscles) + j + 1]``."""

class TriangleMesh:
    """A triangle surface in a bounding-volume hierarchy (immutable, thread-safe)."""

    def __init__(self, vertices: Array, faces: npt.NDArray[np.int64]) -> None:
        """vertices (n, 3) m float64, faces (m, 3) int64 vertex indices."""
    @property
    def n_triangles(self) -> int: ...
    def segment_hits(self, a: Array, b: Array) -> tuple[list[int], Array]:
        """Segments a[k] -> b[k] ((s, 3) m each): (hits per segment (s,), their sorted parameters
        t in [0, 1] segment after segment (sum of the counts,)); meetings within 1e-9 m merged."""

class VoxelField:
    """A field and its gradient on a voxel grid, with the muscle's voxels (immutable, thread-safe)."""

    def __init__(
        self,
        values: npt.NDArray[np.float64],
        inside: npt.NDArray[np.bool_],
        near: npt.NDArray[np.int64],
        corner: Array,
        pitch: float,
    ) -> None:
        """values (nx, ny, nz, 4) u and its gradient (1/m); inside (nx, ny, nz) bool; near
        (nx, ny, nz) flat C-order index of each voxel's nearest inside voxel; corner (3,) the
        first voxel's centre (m); pitch the voxel size (m)."""
    def trace(
        self, starts: Array, sign: float, *, step_m: float, max_steps: int, end_u: float, levels: int
    ) -> Array:
        """Streamlines from starts (k, 3) m up the field (sign 1) or down it (-1), each sampled
        at ``levels`` field values from 0 to 1: (k, levels, 3) m."""

def pull_straight(polylines: list[Array], bones: list[TriangleMesh], *, margin_m: float) -> list[list[int]]:
    """Indices kept when each polyline ((m_j, 3) m, first point an attachment) is pulled straight
    against ``bones``: from each kept point the farthest whose chord meets the bones no more
    often than the polyline does between them (the attachment's first ``margin_m`` m left out)."""
