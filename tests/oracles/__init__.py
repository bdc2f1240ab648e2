"""Test oracles, independent of the product: a numpy implementation of the generalised force
vector (numpy_effect), a pure-numpy reference kinematics of OpenSim model descriptions
(osim_reference), and OpenSim 4.6 reference runs (opensim_runs). The product never imports them."""
