"""The OpenSim model reader (musdisc.io.osim.reader) and its numpy reference kinematics
(oracles.osim_reference), checked against OpenSim 4.6 itself: coordinates, bodies and muscle
parameters as OpenSim reads them; forward kinematics of every body and every muscle's path length
at the default and random poses (1e-9 m / rad) for gait2392, the LHDL hip and a hand-made model
with every supported joint and function type; every function type against OpenSim's class; and
bad input (OpenSim 3 file, unknown joint or function type, missing file).

What OpenSim reads and computes for gait2392 and the LHDL hip is committed (tests/reference/
*_model.json, made by oracles.opensim_values.model_facts), so those need no opensim; the hand-made
model (written by the test) and the function classes are run in OpenSim live (marked opensim)."""

from __future__ import annotations

import functools
import json
import warnings

import numpy as np
import pytest

from musdisc.errors import MalformedFileError, MissingFileError, OpenSimWarning
from musdisc.io import shared_data_dir
from musdisc.io.osim.reader import read_osim
from oracles import osim_reference as ref
from oracles import reference
from oracles.opensim_values import model_facts

OPENSIM = pytest.mark.opensim

TOL = 1e-9  # m and rad
MODELS = {
    "gait2392": ("gait2392", "subject01_simbody.osim"),
    "lhdl": ("lhdl_hip", "opensim", "LHDL_hip_r_v4.osim"),
}

# A model with every supported joint type, non-unit and non-orthogonal axes, chained offset frames,
# relative socket paths, a frame in a body's components, every function type in a CustomJoint,
# conditional and moving path points (one with missing functions), a locked and a clamped
# coordinate, and components that are not represented (wrap sphere, path wrap, coupler
# constraint, coordinate actuator, contact geometry). OpenSim 4.6 loads it.
HAND_MODEL = """<?xml version="1.0" encoding="UTF-8" ?>
<OpenSimDocument Version="40600">
 <Model name="handmade">
  <gravity>0 -9.81 0</gravity>
  <Ground name="ground" />
  <BodySet name="bodyset">
   <objects>
    <Body name="b1"><mass>1.5</mass><mass_center>0.01 0.02 0.03</mass_center>
     <inertia>0.1 0.2 0.3 0.01 0.02 0.03</inertia></Body>
    <Body name="b2"><mass>2</mass><mass_center>0 -0.1 0</mass_center>
     <inertia>0.2 0.1 0.2 0 0 0</inertia>
     <components>
      <PhysicalOffsetFrame name="b2_site">
       <socket_parent>..</socket_parent>
       <translation>0.02 -0.05 0.01</translation>
       <orientation>0.4 -0.3 1.1</orientation>
      </PhysicalOffsetFrame>
     </components>
     <WrapObjectSet name="wrapobjectset">
      <objects>
       <WrapSphere name="far_sphere"><translation>5 5 5</translation><radius>0.001</radius></WrapSphere>
      </objects>
     </WrapObjectSet>
    </Body>
    <Body name="b3"><mass>1</mass><mass_center>0 0 0</mass_center>
     <inertia>0.1 0.1 0.1 0 0 0</inertia></Body>
    <Body name="b4"><mass>1</mass><inertia>0.1 0.1 0.1 0 0 0</inertia></Body>
    <Body name="b5"><mass>1</mass><inertia>0.1 0.1 0.1 0 0 0</inertia></Body>
    <Body name="b6"><mass>1</mass><inertia>0.1 0.1 0.1 0 0 0</inertia></Body>
    <Body name="b7"><mass>1</mass><inertia>0.1 0.1 0.1 0 0 0</inertia></Body>
    <Body name="b8"><mass>1</mass><inertia>0.1 0.1 0.1 0 0 0</inertia></Body>
    <Body name="b9"><mass>1</mass><inertia>0.1 0.1 0.1 0 0 0</inertia></Body>
   </objects>
  </BodySet>
  <JointSet name="jointset">
   <objects>
    <CustomJoint name="custom">
     <socket_parent_frame>/ground</socket_parent_frame>
     <socket_child_frame>b1_offset</socket_child_frame>
     <coordinates>
      <Coordinate name="c_b"><range>-1.2 1.2</range><default_value>0.1</default_value></Coordinate>
      <Coordinate name="c_a"><range>-1.5 1.5</range><default_value>0.3</default_value></Coordinate>
      <Coordinate name="c_c"><range>-0.2 0.4</range><clamped>true</clamped></Coordinate>
     </coordinates>
     <frames>
      <PhysicalOffsetFrame name="b1_offset">
       <socket_parent>../../../bodyset/b1</socket_parent>
       <translation>0.1 -0.2 0.05</translation>
       <orientation>0.2 0.5 -0.7</orientation>
      </PhysicalOffsetFrame>
     </frames>
     <SpatialTransform>
      <TransformAxis name="rotation1">
       <coordinates>c_a</coordinates>
       <axis>0 0 2</axis>
       <LinearFunction name="function"><coefficients>1 0</coefficients></LinearFunction>
      </TransformAxis>
      <TransformAxis name="rotation2">
       <coordinates>c_a</coordinates>
       <axis>1 1 0</axis>
       <NaturalCubicSpline name="function">
        <x>-1 -0.4 0 0.3 1</x>
        <y>0.2 -0.1 0 0.15 -0.3</y>
       </NaturalCubicSpline>
      </TransformAxis>
      <TransformAxis name="rotation3">
       <coordinates>c_b</coordinates>
       <axis>0.3 -1 0.2</axis>
       <LinearFunction name="function"><coefficients>-1 0.2</coefficients></LinearFunction>
      </TransformAxis>
      <TransformAxis name="translation1">
       <coordinates>c_a</coordinates>
       <axis>2 0 0</axis>
       <PiecewiseLinearFunction name="function">
        <x>-1 0 0.5 1</x>
        <y>0.05 0 0.02 -0.04</y>
       </PiecewiseLinearFunction>
      </TransformAxis>
      <TransformAxis name="translation2">
       <coordinates>c_b</coordinates>
       <axis>0 1 1</axis>
       <MultiplierFunction name="function">
        <function><SimmSpline><x>-1 0 1</x><y>0.1 0.3 0.2</y></SimmSpline></function>
        <scale>0.5</scale>
       </MultiplierFunction>
      </TransformAxis>
      <TransformAxis name="translation3">
       <coordinates>c_c</coordinates>
       <axis>0 0 1</axis>
       <PolynomialFunction name="function">
        <coefficients>0.1 -0.2 0.05</coefficients>
       </PolynomialFunction>
      </TransformAxis>
     </SpatialTransform>
    </CustomJoint>
    <PinJoint name="pin">
     <socket_parent_frame>b1_tilted</socket_parent_frame>
     <socket_child_frame>/bodyset/b2</socket_child_frame>
     <coordinates>
      <Coordinate name="pin_q"><range>-1 1</range><default_value>-0.2</default_value></Coordinate>
     </coordinates>
     <frames>
      <PhysicalOffsetFrame name="b1_base">
       <socket_parent>/bodyset/b1</socket_parent>
       <translation>0 0.3 0</translation>
       <orientation>0.1 0.2 0.3</orientation>
      </PhysicalOffsetFrame>
      <PhysicalOffsetFrame name="b1_tilted">
       <socket_parent>../b1_base</socket_parent>
       <translation>0.05 0 0.02</translation>
       <orientation>-0.6 0.2 0.9</orientation>
      </PhysicalOffsetFrame>
     </frames>
    </PinJoint>
    <BallJoint name="ball">
     <socket_parent_frame>b2_offset</socket_parent_frame>
     <socket_child_frame>b3_offset</socket_child_frame>
     <coordinates>
      <Coordinate name="ball_x"><range>-1 1</range></Coordinate>
      <Coordinate name="ball_y"><range>-1 1</range><default_value>0.2</default_value>
       <locked>true</locked></Coordinate>
      <Coordinate name="ball_z"><range>-1 1</range></Coordinate>
     </coordinates>
     <frames>
      <PhysicalOffsetFrame name="b2_offset">
       <socket_parent>/bodyset/b2</socket_parent>
       <translation>0 -0.4 0.1</translation>
       <orientation>0.3 0 0.1</orientation>
      </PhysicalOffsetFrame>
      <PhysicalOffsetFrame name="b3_offset">
       <socket_parent>/bodyset/b3</socket_parent>
       <translation>0 0.1 0</translation>
       <orientation>0 0.4 0</orientation>
      </PhysicalOffsetFrame>
     </frames>
    </BallJoint>
    <FreeJoint name="free">
     <socket_parent_frame>b3_offset</socket_parent_frame>
     <socket_child_frame>b4_offset</socket_child_frame>
     <coordinates>
      <Coordinate name="free_rx"><range>-1 1</range></Coordinate>
      <Coordinate name="free_ry"><range>-1 1</range></Coordinate>
      <Coordinate name="free_rz"><range>-1 1</range></Coordinate>
      <Coordinate name="free_tx"><range>-0.5 0.5</range></Coordinate>
      <Coordinate name="free_ty"><range>-0.5 0.5</range></Coordinate>
      <Coordinate name="free_tz"><range>-0.5 0.5</range></Coordinate>
     </coordinates>
     <frames>
      <PhysicalOffsetFrame name="b3_offset">
       <socket_parent>/bodyset/b3</socket_parent>
       <translation>0.1 -0.3 0</translation>
       <orientation>0 0 0.5</orientation>
      </PhysicalOffsetFrame>
      <PhysicalOffsetFrame name="b4_offset">
       <socket_parent>/bodyset/b4</socket_parent>
       <translation>0 0.05 0.05</translation>
       <orientation>0.2 -0.1 0</orientation>
      </PhysicalOffsetFrame>
     </frames>
    </FreeJoint>
    <SliderJoint name="slider">
     <socket_parent_frame>b4_offset</socket_parent_frame>
     <socket_child_frame>/bodyset/b5</socket_child_frame>
     <coordinates>
      <Coordinate name="slide"><range>-0.3 0.3</range></Coordinate>
     </coordinates>
     <frames>
      <PhysicalOffsetFrame name="b4_offset">
       <socket_parent>/bodyset/b4</socket_parent>
       <translation>0 -0.2 0</translation>
       <orientation>0.7 0.1 -0.4</orientation>
      </PhysicalOffsetFrame>
     </frames>
    </SliderJoint>
    <WeldJoint name="weld">
     <socket_parent_frame>b5_offset</socket_parent_frame>
     <socket_child_frame>/bodyset/b6</socket_child_frame>
     <frames>
      <PhysicalOffsetFrame name="b5_offset">
       <socket_parent>/bodyset/b5</socket_parent>
       <translation>0.1 0.1 -0.1</translation>
       <orientation>1 -0.5 0.25</orientation>
      </PhysicalOffsetFrame>
     </frames>
    </WeldJoint>
    <GimbalJoint name="gimbal">
     <socket_parent_frame>/bodyset/b6</socket_parent_frame>
     <socket_child_frame>b7_offset</socket_child_frame>
     <coordinates>
      <Coordinate name="gim_1"><range>-1 1</range></Coordinate>
      <Coordinate name="gim_2"><range>-1 1</range></Coordinate>
      <Coordinate name="gim_3"><range>-1 1</range></Coordinate>
     </coordinates>
     <frames>
      <PhysicalOffsetFrame name="b7_offset">
       <socket_parent>/bodyset/b7</socket_parent>
       <translation>0.02 0.1 0</translation>
       <orientation>-0.3 0.3 0.6</orientation>
      </PhysicalOffsetFrame>
     </frames>
    </GimbalJoint>
    <UniversalJoint name="universal">
     <socket_parent_frame>b7_offset</socket_parent_frame>
     <socket_child_frame>/bodyset/b8</socket_child_frame>
     <coordinates>
      <Coordinate name="uni_1"><range>-1 1</range></Coordinate>
      <Coordinate name="uni_2"><range>-1 1</range></Coordinate>
     </coordinates>
     <frames>
      <PhysicalOffsetFrame name="b7_offset">
       <socket_parent>/bodyset/b7</socket_parent>
       <translation>0 -0.25 0</translation>
       <orientation>0.5 0.5 0</orientation>
      </PhysicalOffsetFrame>
     </frames>
    </UniversalJoint>
    <PlanarJoint name="planar">
     <socket_parent_frame>b8_offset</socket_parent_frame>
     <socket_child_frame>b9_offset</socket_child_frame>
     <coordinates>
      <Coordinate name="pl_rz"><range>-1 1</range></Coordinate>
      <Coordinate name="pl_tx"><range>-0.2 0.2</range></Coordinate>
      <Coordinate name="pl_ty"><range>-0.2 0.2</range></Coordinate>
     </coordinates>
     <frames>
      <PhysicalOffsetFrame name="b8_offset">
       <socket_parent>/bodyset/b8</socket_parent>
       <translation>0 -0.2 0.1</translation>
       <orientation>0.3 -0.8 0.2</orientation>
      </PhysicalOffsetFrame>
      <PhysicalOffsetFrame name="b9_offset">
       <socket_parent>/bodyset/b9</socket_parent>
       <translation>0.01 0.02 0.03</translation>
       <orientation>0.1 0.2 0.3</orientation>
      </PhysicalOffsetFrame>
     </frames>
    </PlanarJoint>
   </objects>
  </JointSet>
  <ConstraintSet name="constraintset">
   <objects>
    <CoordinateCouplerConstraint name="coupler">
     <isEnforced>false</isEnforced>
     <coupled_coordinates_function>
      <LinearFunction><coefficients>0.5 0</coefficients></LinearFunction>
     </coupled_coordinates_function>
     <independent_coordinate_names>c_a</independent_coordinate_names>
     <dependent_coordinate_name>pl_rz</dependent_coordinate_name>
    </CoordinateCouplerConstraint>
   </objects>
  </ConstraintSet>
  <ForceSet name="forceset">
   <objects>
    <CoordinateActuator name="act"><coordinate>pin_q</coordinate></CoordinateActuator>
    <Thelen2003Muscle name="m_conditional">
     <GeometryPath name="path">
      <PathPointSet>
       <objects>
        <PathPoint name="o">
         <socket_parent_frame>/ground</socket_parent_frame>
         <location>0.1 0.2 0.3</location>
        </PathPoint>
        <ConditionalPathPoint name="via">
         <socket_parent_frame>/bodyset/b1</socket_parent_frame>
         <location>0.05 -0.1 0.02</location>
         <socket_coordinate>/jointset/custom/c_a</socket_coordinate>
         <range>-0.5 0.5</range>
        </ConditionalPathPoint>
        <PathPoint name="i">
         <socket_parent_frame>/bodyset/b2/b2_site</socket_parent_frame>
         <location>0.01 -0.2 0.03</location>
        </PathPoint>
       </objects>
      </PathPointSet>
      <PathWrapSet>
       <objects>
        <PathWrap name="pathwrap"><wrap_object>far_sphere</wrap_object>
         <method>hybrid</method></PathWrap>
       </objects>
      </PathWrapSet>
     </GeometryPath>
     <max_isometric_force>321</max_isometric_force>
     <optimal_fiber_length>0.08</optimal_fiber_length>
     <tendon_slack_length>0.12</tendon_slack_length>
     <pennation_angle_at_optimal>0.1</pennation_angle_at_optimal>
     <max_contraction_velocity>8</max_contraction_velocity>
     <FmaxTendonStrain>0.04</FmaxTendonStrain>
    </Thelen2003Muscle>
    <Millard2012EquilibriumMuscle name="m_moving">
     <GeometryPath name="path">
      <PathPointSet>
       <objects>
        <PathPoint name="o">
         <socket_parent_frame>/jointset/pin/b1_tilted</socket_parent_frame>
         <location>0.02 0.01 0</location>
        </PathPoint>
        <MovingPathPoint name="mov">
         <socket_parent_frame>/bodyset/b2</socket_parent_frame>
         <socket_x_coordinate>/jointset/pin/pin_q</socket_x_coordinate>
         <socket_y_coordinate>/jointset/pin/pin_q</socket_y_coordinate>
         <socket_z_coordinate>/jointset/pin/pin_q</socket_z_coordinate>
         <x_location>
          <SimmSpline><x>-0.5 -0.2 0 0.3 0.5</x><y>0.01 0.03 0.02 0.05 0.04</y></SimmSpline>
         </x_location>
         <z_location>
          <MultiplierFunction>
           <function><LinearFunction><coefficients>0.1 0.02</coefficients></LinearFunction></function>
           <scale>1.5</scale>
          </MultiplierFunction>
         </z_location>
        </MovingPathPoint>
        <MovingPathPoint name="mov_partial">
         <socket_parent_frame>/bodyset/b3</socket_parent_frame>
         <socket_x_coordinate>/jointset/free/free_ty</socket_x_coordinate>
         <socket_y_coordinate>/jointset/free/free_ty</socket_y_coordinate>
         <socket_z_coordinate>/jointset/free/free_ty</socket_z_coordinate>
         <location>0.5 0.5 0.5</location>
         <x_location><Constant><value>0.03</value></Constant></x_location>
         <y_location><LinearFunction><coefficients>2 -0.05</coefficients></LinearFunction></y_location>
        </MovingPathPoint>
        <PathPoint name="i">
         <socket_parent_frame>/jointset/free/b4_offset</socket_parent_frame>
         <location>0 -0.05 0.02</location>
        </PathPoint>
       </objects>
      </PathPointSet>
     </GeometryPath>
    </Millard2012EquilibriumMuscle>
    <Thelen2003Muscle name="m_long">
     <GeometryPath name="path">
      <PathPointSet>
       <objects>
        <PathPoint name="p1"><socket_parent_frame>/bodyset/b1</socket_parent_frame>
         <location>0 0 0.1</location></PathPoint>
        <PathPoint name="p2"><socket_parent_frame>/bodyset/b4</socket_parent_frame>
         <location>0.1 0 0</location></PathPoint>
        <PathPoint name="p3"><socket_parent_frame>/bodyset/b5</socket_parent_frame>
         <location>0 0.1 0</location></PathPoint>
        <PathPoint name="p4"><socket_parent_frame>/bodyset/b6</socket_parent_frame>
         <location>0.03 0 0.1</location></PathPoint>
        <PathPoint name="p5"><socket_parent_frame>/bodyset/b7</socket_parent_frame>
         <location>0 -0.1 0</location></PathPoint>
        <PathPoint name="p6"><socket_parent_frame>/bodyset/b8</socket_parent_frame>
         <location>0.1 0.1 0</location></PathPoint>
        <PathPoint name="p7"><socket_parent_frame>/bodyset/b9</socket_parent_frame>
         <location>0 0 -0.1</location></PathPoint>
       </objects>
      </PathPointSet>
     </GeometryPath>
    </Thelen2003Muscle>
   </objects>
  </ForceSet>
  <MarkerSet name="markerset">
   <objects>
    <Marker name="mk"><socket_parent_frame>/bodyset/b1</socket_parent_frame>
     <location>0.1 0 0</location></Marker>
   </objects>
  </MarkerSet>
  <ContactGeometrySet name="contactgeometryset">
   <objects>
    <ContactHalfSpace name="floor">
     <socket_frame>/ground</socket_frame>
     <location>0 0 0</location>
     <orientation>0 0 -1.5707963267949</orientation>
    </ContactHalfSpace>
   </objects>
  </ContactGeometrySet>
 </Model>
</OpenSimDocument>
"""

# the WrapSphere is represented (it lies far from the path) and the coupler is not enforced, so
# neither is warned about; what is left changes no path and no coordinate's motion
HAND_WARNINGS = [
    "contact geometry ContactHalfSpace 'floor'",
]


# --------------------------------------------------------------------------- fixtures and helpers


def model_path(key: str):
    p = shared_data_dir().joinpath(*MODELS[key])
    if not p.is_file():
        pytest.skip(f"{p} not found (set MUSDISC_SHARED_DATA)")
    return p


@pytest.fixture(scope="module")
def osim():
    return pytest.importorskip("opensim", reason="OpenSim 4.6 (pip install opensim) is not importable")


@pytest.fixture(scope="module")
def hand_path(tmp_path_factory):
    p = tmp_path_factory.mktemp("hand") / "handmade.osim"
    p.write_text(HAND_MODEL, encoding="utf-8")
    return p


def read_hand(path) -> dict:
    with pytest.warns(OpenSimWarning) as record:
        model = read_osim(path)
    messages = [str(w.message) for w in record]
    for expected in HAND_WARNINGS:
        assert any(expected in m for m in messages), (expected, messages)
    assert len(model["warnings"]) == len(HAND_WARNINGS)
    return model


class Loaded:
    """The model dict, the OpenSim model and its state, loaded once per model."""

    def __init__(self, osim, path, tmp_dir, dict_model):
        with pytest.MonkeyPatch.context() as mp:
            mp.chdir(tmp_dir)  # OpenSim writes opensim.log into the working directory
            self.model = osim.Model(str(path))
            self.state = self.model.initSystem()
        self.osim = osim
        self.md = dict_model

    def set_pose(self, q):
        cs = self.model.getCoordinateSet()
        for c, v in zip(self.md["coordinates"], q, strict=True):
            coord = cs.get(c["name"])
            if not c["locked"]:
                coord.setValue(self.state, float(v), False)
        self.model.realizePosition(self.state)
        # what OpenSim holds (a locked coordinate keeps its value) must be what we compute with
        back = np.array([cs.get(c["name"]).getValue(self.state) for c in self.md["coordinates"]])
        np.testing.assert_array_equal(back, q)


class Facts:
    """The model dict and what OpenSim reads and computes for the model (the dict of
    oracles.opensim_values.model_facts: a committed reference, read when a test first asks so that
    a missing or stale one fails that test, or for the hand-made model a live run), with look-ups
    by name."""

    POSE_SETS = {"kinematics": (5, 2392), "paths": (2, 7)}  # the default pose and n random (seed)

    def __init__(self, dict_model, load):
        self.md = dict_model
        self._load = load

    @functools.cached_property
    def facts(self) -> dict:
        return self._load()

    @functools.cached_property
    def coordinates(self) -> dict:
        return {c["name"]: c for c in self.facts["coordinates"]}

    @functools.cached_property
    def bodies(self) -> dict:
        return {b["name"]: b for b in self.facts["bodies"]}

    @functools.cached_property
    def joints(self) -> dict:
        return {j["name"]: j for j in self.facts["joints"]}

    @functools.cached_property
    def muscles(self) -> dict:
        return {m["name"]: m for m in self.facts["muscles"]}

    @functools.cached_property
    def body_index(self) -> dict:
        return {b["name"]: i for i, b in enumerate(self.facts["bodies"])}

    @functools.cached_property
    def muscle_index(self) -> dict:
        return {m["name"]: i for i, m in enumerate(self.facts["muscles"])}

    def poses(self, pose_set: str) -> list[tuple[np.ndarray, dict]]:
        """(q in the dict's coordinate order, the pose's values) for each pose of the set."""
        index = {c["name"]: i for i, c in enumerate(self.facts["coordinates"])}
        out = []
        for pose in self.facts["pose_sets"][pose_set]:
            order = [index[c["name"]] for c in self.md["coordinates"]]
            q = np.array([pose["q"][i] for i in order])
            # what OpenSim holds (a locked coordinate keeps its value) must be what we compute with
            back = np.array([pose["q_opensim"][i] for i in order])
            np.testing.assert_array_equal(back, q)
            out.append((q, pose))
        return out


@pytest.fixture(scope="module", params=["gait2392", "lhdl", pytest.param("hand", marks=OPENSIM)])
def loaded(request, hand_path):
    if request.param == "hand":
        pytest.importorskip("opensim", reason="OpenSim 4.6 (pip install opensim) is not importable")
        md = read_hand(hand_path)
        facts = model_facts(hand_path, Facts.POSE_SETS)
        return Facts(md, lambda: facts)
    md = read_osim(model_path(request.param))
    return Facts(md, lambda: reference.values(f"{request.param}_model"))


def transform(x) -> np.ndarray:
    out = np.eye(4)
    r, p = x.R(), x.p()
    for i in range(3):
        for j in range(3):
            out[i, j] = r.get(i, j)
        out[i, 3] = p.get(i)
    return out


# --------------------------------------------------------------------------- the dict itself


@pytest.mark.parametrize("key", list(MODELS))
def test_plain_json_with_the_documented_keys(key):
    md = read_osim(model_path(key))
    assert json.loads(json.dumps(md)) == md
    assert set(md) == {"name", "source", "gravity", "bodies", "coordinates", "joints", "muscles", "couplers",
                       "other_forces", "wrapping", "warnings", "unrepresented"}
    assert md["wrapping"] == "opensim" and md["unrepresented"] == []
    assert md["bodies"][0] == {"name": "ground", "mass": 0.0, "com": [0.0] * 3, "inertia": [0.0] * 6}
    for b in md["bodies"]:
        assert set(b) == {"name", "mass", "com", "inertia"} and len(b["com"]) == 3 and len(b["inertia"]) == 6
    for c in md["coordinates"]:
        assert set(c) == {"name", "joint", "default", "range", "locked", "clamped", "motion_type"}
        assert c["motion_type"] in ("rotational", "translational", "coupled")
    for j in md["joints"]:
        assert set(j) == {"name", "type", "parent", "child", "parent_offset", "child_offset", "axes"}
        for side in ("parent_offset", "child_offset"):
            assert set(j[side]) == {"translation", "orientation"}
        if j["type"] == "CustomJoint":
            kinds = [a["kind"] for a in j["axes"]]
            assert kinds == ["rotation"] * 3 + ["translation"] * 3
        for a in j["axes"]:
            assert set(a) == {"kind", "axis", "coordinates", "function"}
            assert abs(np.linalg.norm(a["axis"]) - 1.0) < 1e-15
    for m in md["muscles"]:
        assert {"name", "class", "max_isometric_force", "optimal_fiber_length", "tendon_slack_length",
                "pennation_angle", "max_contraction_velocity", "properties", "curves", "points"} == set(m)
        assert all(k.endswith("Curve") and isinstance(v, dict) for k, v in m["curves"].items())
        for p in m["points"]:
            base = {"name", "type", "body", "frame_offset", "location"}
            extra = {"fixed": set(), "conditional": {"coordinate", "range"},
                     "moving": {"x", "y", "z", "x_coordinate", "y_coordinate", "z_coordinate"}}[p["type"]]
            assert set(p) == base | extra
    assert md["warnings"] == []


def test_gait2392_has_what_the_brief_says():
    md = read_osim(model_path("gait2392"))
    assert len(md["coordinates"]) == 23 and len(md["muscles"]) == 92
    assert {m["class"] for m in md["muscles"]} == {"Thelen2003Muscle"}
    kinds = {p["type"] for m in md["muscles"] for p in m["points"]}
    assert kinds == {"fixed", "conditional", "moving"}
    functions = set()

    def collect(f):
        functions.add(f["type"])
        if f["type"] == "Multiplier":
            collect(f["function"])

    for j in md["joints"]:
        for a in j["axes"]:
            collect(a["function"])
    assert functions == {"Constant", "Linear", "Multiplier", "SimmSpline"}
    knee = next(j for j in md["joints"] if j["name"] == "knee_r")
    assert knee["axes"][3]["function"]["type"] == "Multiplier"
    assert knee["axes"][3]["function"]["function"]["type"] == "SimmSpline"
    rect = next(m for m in md["muscles"] if m["name"] == "rect_fem_r")
    assert rect["properties"]["FmaxTendonStrain"] == 0.033 and rect["properties"]["appliesForce"] == "true"


def test_lhdl_offsets_are_the_files_numbers():
    md = read_osim(model_path("lhdl"))
    hip = md["joints"][1]
    assert hip["name"] == "hip_r" and hip["parent"] == 1 and hip["child"] == 2
    assert hip["parent_offset"] == {"translation": [0.143478, 0.243439, -0.43267],
                                    "orientation": [-2.77372, -1.56193, 1.80849]}
    assert md["joints"][0]["parent_offset"] == {"translation": [0.0] * 3, "orientation": [0.0] * 3}


# --------------------------------------------------------------------------- against OpenSim


MOTION = {1: "rotational", 2: "translational", 3: "coupled"}


def test_coordinates_equal_opensims(loaded):
    md, facts = loaded.md, loaded.facts
    assert [c["name"] for c in facts["coordinates"]] == [c["name"] for c in md["coordinates"]]
    for c in md["coordinates"]:
        oc = loaded.coordinates[c["name"]]
        assert c["range"] == oc["range"]  # [getRangeMin(), getRangeMax()]
        assert c["default"] == oc["default_value"]
        assert c["locked"] == oc["default_locked"] == oc["locked"]  # getLocked(initial state)
        assert c["clamped"] == oc["default_clamped"]
        assert c["motion_type"] == MOTION[oc["motion_type"]], c["name"]
        assert md["joints"][c["joint"]]["name"] == oc["joint"]


def test_bodies_and_joint_topology_equal_opensims(loaded):
    md, facts = loaded.md, loaded.facts
    assert [b["name"] for b in md["bodies"][1:]] == [b["name"] for b in facts["bodies"]]
    for b in md["bodies"][1:]:
        ob = loaded.bodies[b["name"]]
        assert b["mass"] == ob["mass"]
        assert b["com"] == ob["mass_center"]
        assert b["inertia"] == ob["inertia"]  # moments then products, about the mass centre, body frame
    assert [j["name"] for j in md["joints"]] == [j["name"] for j in facts["joints"]]
    for j in md["joints"]:
        oj = loaded.joints[j["name"]]
        assert j["type"] == oj["class"]
        assert md["bodies"][j["parent"]]["name"] == oj["parent_body"]  # the parent frame's base frame
        assert md["bodies"][j["child"]]["name"] == oj["child_body"]
    assert md["gravity"] == facts["gravity"]


def test_muscle_parameters_equal_opensims(loaded):
    md, facts = loaded.md, loaded.facts
    assert [m["name"] for m in md["muscles"]] == [m["name"] for m in facts["muscles"]]
    for m in md["muscles"]:
        om = loaded.muscles[m["name"]]
        assert m["class"] == om["class"]
        assert m["max_isometric_force"] == om["max_isometric_force"]
        assert m["optimal_fiber_length"] == om["optimal_fiber_length"]
        assert m["tendon_slack_length"] == om["tendon_slack_length"]
        assert m["pennation_angle"] == om["pennation_angle"]
        assert m["max_contraction_velocity"] == om["max_contraction_velocity"]
        assert len(m["points"]) == om["path_points"]


def test_forward_kinematics_equals_opensim(loaded):
    md = loaded.md
    for q, pose in loaded.poses("kinematics"):
        x = ref.body_transforms(md, q)
        np.testing.assert_array_equal(x[0], np.eye(4))
        for i, b in enumerate(md["bodies"][1:], start=1):
            expected = np.array(pose["transforms"][loaded.body_index[b["name"]]])  # getTransformInGround
            np.testing.assert_allclose(x[i], expected, rtol=0, atol=TOL, err_msg=b["name"])


def test_muscle_lengths_equal_opensim(loaded):
    md = loaded.md
    conditional_states = {}
    for q, pose in loaded.poses("kinematics"):
        for m in md["muscles"]:
            expected = pose["lengths"][loaded.muscle_index[m["name"]]]  # getLength
            assert abs(ref.muscle_length(md, m, q) - expected) < TOL, m["name"]
            for k, p in enumerate(m["points"]):
                if p["type"] == "conditional":
                    conditional_states.setdefault((m["name"], k), set()).add(ref.point_active(p, q))
    if md["name"] in ("subject01", "handmade"):
        # the poses switch conditional points on and off, so both branches are compared
        assert any(v == {True, False} for v in conditional_states.values())


def test_path_points_in_ground_equal_opensim(loaded):
    md = loaded.md
    for q, pose in loaded.poses("paths"):
        for m in md["muscles"]:
            ours = ref.muscle_path(md, m, q)
            theirs = np.array(pose["paths"][loaded.muscle_index[m["name"]]])  # getCurrentPath in ground
            np.testing.assert_allclose(ours, theirs, rtol=0, atol=TOL, err_msg=m["name"])


@OPENSIM
def test_hand_model_outside_the_ranges(osim, hand_path, tmp_path):
    """Spline extrapolation and the clamping of MovingPathPoint coordinates, beyond the ranges."""
    md = read_hand(hand_path)
    lo = np.array([c["range"][0] for c in md["coordinates"]])
    hi = np.array([c["range"][1] for c in md["coordinates"]])
    names = [c["name"] for c in md["coordinates"]]
    loaded = Loaded(osim, hand_path, tmp_path, md)
    locked = np.array([c["locked"] for c in md["coordinates"]])
    for f in (1.4, -0.4):
        q = np.where(locked, ref.default_q(md), lo + f * (hi - lo))
        q[names.index("c_c")] = 0.35  # clamped: keep it in range, as OpenSim would
        loaded.set_pose(q)
        x = ref.body_transforms(md, q)
        for i, b in enumerate(md["bodies"][1:], start=1):
            expected = transform(loaded.model.getBodySet().get(b["name"]).getTransformInGround(loaded.state))
            np.testing.assert_allclose(x[i], expected, rtol=0, atol=TOL, err_msg=b["name"])
        for m in md["muscles"]:
            expected = loaded.model.getMuscles().get(m["name"]).getLength(loaded.state)
            assert abs(ref.muscle_length(md, m, q) - expected) < TOL, m["name"]


def test_hand_model_details(hand_path):
    md = read_hand(hand_path)
    coords = {c["name"]: c for c in md["coordinates"]}
    # CustomJoint coordinates in SpatialTransform order (c_a before c_b, unlike the file)
    assert [c["name"] for c in md["coordinates"]][:3] == ["c_a", "c_b", "c_c"]
    assert coords["c_b"]["motion_type"] == "rotational"  # LinearFunction of slope -1
    assert coords["c_c"]["motion_type"] == "coupled"  # a polynomial only
    # the PathWrap over the (represented) sphere, and no coupler: it is not enforced
    m = next(m for m in md["muscles"] if m["name"] == "m_conditional")
    assert [(w["name"], w["type"], w["radius"], w["method"], w["range"]) for w in m["wraps"]] == [
        ("far_sphere", "WrapSphere", 0.001, "hybrid", [-1, -1])
    ]
    assert md["couplers"] == []
    # forces without a muscle path are listed, not warned about (paths do not depend on them)
    assert [(f["type"], f["name"]) for f in md["other_forces"]] == [("CoordinateActuator", "act")]
    assert coords["ball_y"]["locked"] and coords["c_c"]["clamped"]
    pin = next(j for j in md["joints"] if j["type"] == "PinJoint")
    # b1_tilted is an offset frame on the offset frame b1_base: composed into one offset of b1
    base = ref.offset_transform({"translation": [0, 0.3, 0], "orientation": [0.1, 0.2, 0.3]})
    tilted = ref.offset_transform({"translation": [0.05, 0, 0.02], "orientation": [-0.6, 0.2, 0.9]})
    x = base @ tilted
    np.testing.assert_allclose(ref.offset_transform(pin["parent_offset"]), x, atol=1e-15)
    assert pin["child_offset"] == {"translation": [0.0] * 3, "orientation": [0.0] * 3}
    mov = next(m for m in md["muscles"] if m["name"] == "m_moving")
    assert mov["points"][0]["frame_offset"] is not None and mov["points"][0]["body"] == 1
    partial = mov["points"][2]
    assert partial["z"] == {"type": "Constant", "value": 0.0}  # missing z_location: OpenSim's 0
    assert md["joints"][0]["axes"][1]["function"]["type"] == "NaturalCubicSpline"


def test_relative_body_paths_resolve_like_absolute_ones(hand_path, tmp_path):
    """'../b1' (a body named relative to the joint) reads like '/bodyset/b1'."""
    p = tmp_path / "relative.osim"
    p.write_text(HAND_MODEL.replace("<socket_parent>../../../bodyset/b1</socket_parent>",
                                    "<socket_parent>../b1</socket_parent>"), encoding="utf-8")
    a, b = read_hand(hand_path), read_hand(p)
    a.pop("source")
    b.pop("source")
    assert a == b


@OPENSIM
def test_locked_coordinates_keep_their_value_in_opensim(osim, hand_path, tmp_path):
    """What the reference documents: OpenSim refuses to move a locked coordinate (setValue)."""
    md = read_hand(hand_path)
    loaded = Loaded(osim, hand_path, tmp_path, md)
    coord = loaded.model.getCoordinateSet().get("ball_y")
    coord.setValue(loaded.state, 0.7, False)
    assert coord.getValue(loaded.state) == 0.2 == next(c["default"] for c in md["coordinates"]
                                                       if c["name"] == "ball_y")


# --------------------------------------------------------------------------- functions


KNOTS = {
    "2 knots": ([-1.0, 2.0], [0.5, -0.25]),
    "3 knots": ([-1.0, 0.2, 2.0], [0.5, 1.5, -0.25]),
    "4 knots": ([0.0, 0.5, 1.7, 2.0], [0.0, 1.0, -1.0, 0.3]),
    "uneven": ([0.0, 1.0, 2.5, 3.0, 4.5, 6.0], [0.0, 1.0, -1.0, 2.0, 0.5, 1.0]),
    # gait2392's knee translation and rect_fem_r moving-point splines (close knots near 0)
    "knee": ([-2.0944, -1.74533, -1.39626, -1.0472, -0.698132, -0.349066, -0.174533, 0.197344, 0.337395,
              0.490178, 1.52146, 2.0944],
             [-0.0032, 0.00179, 0.00411, 0.0041, 0.00212, -0.001, -0.0031, -0.005227, -0.005435, -0.005574,
              -0.005435, -0.00525]),
    "patella": ([-2.0944, -1.99997, -1.5708, -1.45752, -1.39626, -1.0472, -0.698132, -0.526391, -0.349066,
                 -0.174533, 0, 0.00017453, 0.00034907, 0.0279253, 0.0872665, 0.174533, 2.0944],
                [0.0155805, 0.0179938, 0.0275081, 0.0296564, 0.0307615, 0.0365695, 0.0422074, 0.0450902,
                 0.048391, 0.0534299, 0.0617576, 0.0617669, 0.0617762, 0.0633083, 0.066994, 0.0733035,
                 0.0573481]),
}


def sample_points(x) -> np.ndarray:
    """Many x: across and outside the knots, the knots themselves and their midpoints."""
    lo, hi = min(x), max(x)
    w = hi - lo
    mids = [(a + b) / 2 for a, b in zip(x, x[1:], strict=False)]
    return np.unique(np.concatenate([np.linspace(lo - 0.6 * w, hi + 0.6 * w, 301), x, mids]))


def xy_function(osim, cls_or_name, x, y, keep: list):
    """An OpenSim x-y function with these knots (``keep`` holds what the SWIG proxy needs alive)."""
    if isinstance(cls_or_name, str):  # a type only registered by name (NaturalCubicSpline)
        obj = osim.OpenSimObject.getDefaultInstanceOfType(cls_or_name).clone()
        keep.append(obj)  # owns the C++ object; the down-cast proxy does not
        f = osim.SimmSpline.safeDownCast(obj)
    else:
        f = cls_or_name()
    keep.append(f)
    for a, b in zip(x, y, strict=True):
        f.addPoint(a, b)
    return f


def assert_same(osim, theirs, ours: dict, xs):
    for v in xs:
        expected = theirs.calcValue(osim.Vector([float(v)]))
        got = ref.eval_function(ours, v)
        assert abs(got - expected) <= 1e-12 * max(1.0, abs(expected)), (ours["type"], v, got, expected)


@OPENSIM
@pytest.mark.parametrize("knots", list(KNOTS))
@pytest.mark.parametrize("kind", ["SimmSpline", "NaturalCubicSpline", "PiecewiseLinear"])
def test_xy_functions_equal_opensims(osim, kind, knots):
    x, y = KNOTS[knots]
    cls = {"SimmSpline": osim.SimmSpline, "NaturalCubicSpline": "NaturalCubicSpline",
           "PiecewiseLinear": osim.PiecewiseLinearFunction}[kind]
    keep: list = []
    assert_same(osim, xy_function(osim, cls, x, y, keep), {"type": kind, "x": x, "y": y}, sample_points(x))


@OPENSIM
def test_natural_cubic_spline_is_read_as_a_simm_spline(osim):
    """OpenSim 4.6 has no NaturalCubicSpline class: the name makes a SimmSpline."""
    o = osim.OpenSimObject.getDefaultInstanceOfType("NaturalCubicSpline")
    assert o.getConcreteClassName() == "SimmSpline"


@OPENSIM
def test_simple_functions_equal_opensims(osim):
    xs = np.linspace(-5, 5, 41)
    assert_same(osim, osim.Constant(-0.75), {"type": "Constant", "value": -0.75}, xs)
    assert_same(osim, osim.LinearFunction(2.5, -0.3), {"type": "Linear", "slope": 2.5, "intercept": -0.3}, xs)
    for coefficients in ([3.0], [1.0, 2.0, 3.0], [0.5, -1.0, 0.0, 2.0, -0.1]):
        f = osim.PolynomialFunction(osim.Vector(coefficients))
        assert_same(osim, f, {"type": "Polynomial", "coefficients": coefficients}, xs)
    # coefficients are highest power first
    assert ref.eval_function({"type": "Polynomial", "coefficients": [1.0, 2.0, 3.0]}, 2.0) == 11.0
    x, y = KNOTS["uneven"]
    keep: list = []
    inner = xy_function(osim, osim.SimmSpline, x, y, keep)
    mult = osim.MultiplierFunction(inner, 1.7)
    inner.thisown = False  # MultiplierFunction adopts its function (C++ ownership)
    nested = {"type": "Multiplier", "scale": 1.7, "function": {"type": "SimmSpline", "x": x, "y": y}}
    assert_same(osim, mult, nested, sample_points(x))
    lin = osim.LinearFunction(1.0, 0.5)
    once = osim.MultiplierFunction(lin, -2.0)
    lin.thisown = False
    twice = osim.MultiplierFunction(once, 0.25)
    once.thisown = False
    linear = {"type": "Linear", "slope": 1.0, "intercept": 0.5}
    inner_m = {"type": "Multiplier", "scale": -2.0, "function": linear}
    assert_same(osim, twice, {"type": "Multiplier", "scale": 0.25, "function": inner_m}, xs)


def test_spline_extrapolates_linearly_with_the_end_slope():
    x, y = KNOTS["uneven"]
    f = {"type": "SimmSpline", "x": x, "y": y}
    b, _, _ = ref.spline_coefficients(x, y)
    for v in (-3.0, -0.5):
        assert ref.eval_function(f, v) == pytest.approx(y[0] + b[0] * (v - x[0]), abs=1e-15)
    for v in (6.5, 10.0):
        assert ref.eval_function(f, v) == pytest.approx(y[-1] + b[-1] * (v - x[-1]), abs=1e-15)
    for xi, yi in zip(x, y, strict=True):
        assert ref.eval_function(f, xi) == pytest.approx(yi, abs=1e-15)


# --------------------------------------------------------------------------- bad input


def test_opensim3_file_says_resave_with_opensim4():
    p = shared_data_dir() / "lhdl_hip" / "opensim" / "LHDL_hip_r.osim"
    if not p.is_file():
        pytest.skip(f"{p} not found (set MUSDISC_SHARED_DATA)")
    with pytest.raises(MalformedFileError) as e:
        read_osim(p)
    msg = str(e.value)
    assert "LHDL_hip_r.osim" in msg and "OpenSim 3" in msg and "OpenSim 4" in msg and "save" in msg


def test_unknown_joint_type_is_named(tmp_path):
    p = tmp_path / "bad_joint.osim"
    p.write_text(HAND_MODEL.replace("<UniversalJoint", "<EllipsoidJoint").replace(
        "</UniversalJoint>", "</EllipsoidJoint>"), encoding="utf-8")
    with pytest.raises(MalformedFileError) as e:
        read_osim(p)
    msg = str(e.value)
    assert "EllipsoidJoint" in msg and "'universal'" in msg and "bad_joint.osim" in msg and "line" in msg


def test_unknown_function_type_is_named(tmp_path):
    p = tmp_path / "bad_function.osim"
    p.write_text(HAND_MODEL.replace("PiecewiseLinearFunction", "GCVSpline"), encoding="utf-8")
    with pytest.raises(MalformedFileError) as e:
        read_osim(p)
    msg = str(e.value)
    assert "GCVSpline" in msg and "translation1" in msg and "'custom'" in msg and "bad_function.osim" in msg


def test_socket_naming_nothing_is_an_error(tmp_path):
    p = tmp_path / "bad_socket.osim"
    bad = HAND_MODEL.replace("<socket_parent_frame>/bodyset/b5</socket_parent_frame>",
                             "<socket_parent_frame>/bodyset/nope</socket_parent_frame>")
    p.write_text(bad, encoding="utf-8")
    with pytest.raises(MalformedFileError, match="nope"):
        read_osim(p)


def test_missing_file(tmp_path):
    with pytest.raises(MissingFileError, match="no_such.osim"):
        read_osim(tmp_path / "no_such.osim")


def test_bad_xml_names_the_line(tmp_path):
    p = tmp_path / "broken.osim"
    p.write_text(HAND_MODEL.replace("</BodySet>", "</BodySett>"), encoding="utf-8")
    line = HAND_MODEL[: HAND_MODEL.index("</BodySet>")].count("\n") + 1
    with pytest.raises(MalformedFileError, match=f"broken.osim line {line}"):
        read_osim(p)


def test_warnings_can_be_silenced(hand_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OpenSimWarning)
        md = read_osim(hand_path)
    assert len(md["warnings"]) == len(HAND_WARNINGS)
    assert issubclass(OpenSimWarning, UserWarning)


# ------------------------------------------------------------------ wrap objects and couplers: bad input

_RAJAGOPAL = ("opensim_models", "Rajagopal2016.osim")
_COUPLER = '<CoordinateCouplerConstraint name="patellofemoral_knee_angle_r_con">'


def _rajagopal_variant(tmp_path, old: str, new: str, after: str = ""):
    """Rajagopal2016 with the first ``old`` (after ``after``) replaced by ``new``."""
    src = shared_data_dir().joinpath(*_RAJAGOPAL)
    if not src.is_file():
        pytest.skip(f"{src} not found (set MUSDISC_SHARED_DATA)")
    text = src.read_text(encoding="utf-8")
    i = text.index(after) if after else 0
    j = text.index(old, i)
    p = tmp_path / "variant.osim"
    p.write_text(text[:j] + new + text[j + len(old):], encoding="utf-8")
    return p


GMAX = '<WrapCylinder name="Gmax1_at_pelvis_r">'
GMAX_PATH = "<wrap_object>Gmax1_at_pelvis_r</wrap_object>"
#: case: (text, replacement, after this text, the message expected)
BAD_INPUT = {
    # a cylinder radius that is not positive: the file, the line, the wrap object and the fix
    "radius": (
        GMAX, GMAX + "<radius>-0.04</radius>", "",
        r"variant\.osim line \d+: <WrapCylinder name='Gmax1_at_pelvis_r'>: radius -0\.04 must be positive",
    ),
    "quadrant": (
        "<quadrant>-x</quadrant>", "<quadrant>sideways</quadrant>", GMAX,
        r"<WrapCylinder name='Gmax1_at_pelvis_r'>: quadrant 'sideways' is not one of",
    ),
    "wrap-object": (
        GMAX_PATH, GMAX_PATH.replace("pelvis", "nowhere"), "",
        r"wraps over 'Gmax1_at_nowhere_r', which is no wrap object of the model .*fix the PathWrap",
    ),
    "coupler-coordinate": (
        "knee_angle_r</independent_coordinate_names>", "knee_angle_x</independent_coordinate_names>",
        _COUPLER, r"'patellofemoral_knee_angle_r_con'>: coordinate 'knee_angle_x' is not a coordinate",
    ),
    "coupler-function": (
        "<coefficients> 1 0</coefficients>", "<coefficients> 1 0 0 7</coefficients>", _COUPLER,
        r"variant\.osim line \d+: <LinearFunction>: a LinearFunction needs 2 coefficients",
    ),
}


@pytest.mark.parametrize("case", list(BAD_INPUT))
def test_bad_wrap_objects_and_couplers_are_named(tmp_path, case):
    from musdisc.errors import MalformedFileError

    old, new, after, expected = BAD_INPUT[case]
    with pytest.raises(MalformedFileError, match=expected):
        read_osim(_rajagopal_variant(tmp_path, old, new, after))


def test_an_unrepresented_wrap_object_is_refused_unless_allowed(tmp_path):
    from musdisc.errors import UnrepresentedComponentError

    path = _rajagopal_variant(tmp_path, GMAX, GMAX.replace("WrapCylinder", "WrapCylinderObst"))
    text = path.read_text()
    i = text.index('<WrapCylinderObst name="Gmax1_at_pelvis_r">')
    path.write_text(text[:i] + text[i:].replace("</WrapCylinder>", "</WrapCylinderObst>", 1))
    with pytest.raises(UnrepresentedComponentError, match=r"muscle 'glmax1_r' wraps over WrapCylinderObst "
                       r"'Gmax1_at_pelvis_r' on body 'pelvis'.*--allow-unrepresented"):
        read_osim(path)
    with pytest.warns(OpenSimWarning, match="allowed: results that depend on it are marked"):
        md = read_osim(path, allow_unrepresented=True)
    assert any("glmax1_r" in u for u in md["unrepresented"])


# --------------------------------------------------------------------------- a model's <defaults>

#: properties removed from two arm26 muscles and one coordinate, given instead by <defaults>
_DEFAULTS_BLOCK = """<defaults>
 <Thelen2003Muscle name="default">
  <max_isometric_force>1234</max_isometric_force>
  <optimal_fiber_length>0.123</optimal_fiber_length>
  <tendon_slack_length>0.111</tendon_slack_length>
  <max_contraction_velocity>7</max_contraction_velocity>
 </Thelen2003Muscle>
 <Coordinate name="default"><default_value>0.3</default_value></Coordinate>
 <Millard2012EquilibriumMuscle name="default">
  <max_isometric_force>55</max_isometric_force>
 </Millard2012EquilibriumMuscle>
</defaults>"""
_DEFAULTED = ("max_isometric_force", "optimal_fiber_length", "tendon_slack_length",
              "max_contraction_velocity")


def _arm26_with_defaults(tmp_path):
    """arm26 with a <defaults> block, TRIlat and BRA without the defaulted properties (TRIlat keeps
    its own max_isometric_force), r_elbow_flex without its default_value."""
    import re

    src = shared_data_dir() / "opensim_models" / "arm26.osim"
    if not src.is_file():
        pytest.skip(f"{src} not found (set MUSDISC_SHARED_DATA)")
    text = src.read_text(encoding="utf-8")

    def strip(text: str, start: str, end: str, tags) -> str:
        i = text.index(start)
        j = text.index(end, i)
        block = text[i:j]
        for tag in tags:
            block = re.sub(rf"\s*<{tag}>[^<]*</{tag}>", "", block, count=1)
        return text[:i] + block + text[j:]

    text = strip(text, '<Thelen2003Muscle name="TRIlat">', "</Thelen2003Muscle>", _DEFAULTED[1:])
    text = strip(text, '<Thelen2003Muscle name="BRA">', "</Thelen2003Muscle>", _DEFAULTED)
    text = strip(text, '<Coordinate name="r_elbow_flex">', "</Coordinate>", ["default_value"])
    text = text.replace('<Model name="arm26">', '<Model name="arm26">\n' + _DEFAULTS_BLOCK, 1)
    p = tmp_path / "arm26_defaults.osim"
    p.write_text(text, encoding="utf-8")
    return p


def test_model_defaults_fill_what_objects_omit(tmp_path):
    """An object's own property wins; an omitted one takes its type's <defaults> object (not
    another type's, not OpenSim's built-in default)."""
    md = read_osim(_arm26_with_defaults(tmp_path))
    muscles = {m["name"]: m for m in md["muscles"]}
    bra, trilat, trilong = muscles["BRA"], muscles["TRIlat"], muscles["TRIlong"]
    assert [bra[k] for k in _DEFAULTED] == [1234.0, 0.123, 0.111, 7.0]
    assert trilat["max_isometric_force"] == pytest.approx(624.3)  # its own
    assert [trilat[k] for k in _DEFAULTED[1:]] == [0.123, 0.111, 7.0]
    assert trilong["max_isometric_force"] == pytest.approx(798.52)  # untouched
    coords = {c["name"]: c for c in md["coordinates"]}
    assert coords["r_elbow_flex"]["default"] == 0.3
    assert coords["r_shoulder_elev"]["default"] == 0.0


@OPENSIM
def test_model_defaults_equal_opensims(osim, tmp_path):
    """The same file in OpenSim 4.6: every muscle's parameters and every coordinate's default."""
    p = _arm26_with_defaults(tmp_path)
    md = read_osim(p)
    facts = model_facts(p)
    theirs = {m["name"]: m for m in facts["muscles"]}
    for m in md["muscles"]:
        for key in (*_DEFAULTED, "pennation_angle"):
            assert m[key] == pytest.approx(theirs[m["name"]][key], rel=1e-12), (m["name"], key)
    theirs_c = {c["name"]: c for c in facts["coordinates"]}
    for c in md["coordinates"]:
        assert c["default"] == pytest.approx(theirs_c[c["name"]]["default_value"], abs=1e-12), c["name"]
    assert theirs["BRA"]["max_isometric_force"] == 1234.0  # the check is not vacuous


def test_a_defaults_block_that_multiplies_the_model_is_refused(tmp_path):
    """A <defaults> object with very many properties, on very many objects: refused by name."""
    props = "".join(f"<p{i}>1</p{i}>" for i in range(3000))
    bodies = "".join(f'<Body name="b{i}"><mass>1</mass></Body>' for i in range(400))
    p = tmp_path / "big.osim"
    p.write_text(f"""<?xml version="1.0"?><OpenSimDocument Version="40600"><Model name="m">
<defaults><Body name="default">{props}</Body></defaults>
<Ground name="ground"/><BodySet name="bodyset"><objects>{bodies}</objects></BodySet>
</Model></OpenSimDocument>""",
                 encoding="utf-8")
    with pytest.raises(MalformedFileError, match=r"big\.osim line 2: the <defaults> block would add"):
        read_osim(p)
