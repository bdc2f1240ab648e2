//! The helpers of OpenSim's WrapMath that the wrap objects share.
