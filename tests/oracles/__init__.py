"""Test oracles, independent of the product: a numpy implementation of the generalised force
vector (numpy_effect), of the volume paths' streamlines and string pulling
(numpy_volume_paths), moment arms as -dL/dq by central differences (finite_differences), a
pure-numpy reference kinematics of OpenSim model descriptions
(osim_reference), OpenSim 4.6 reference runs of its tools (opensim_runs) and values read through
its API (opensim_values), and the committed OpenSim reference files of tests/reference that tests
read instead of running OpenSim (reference). The product never imports them."""
