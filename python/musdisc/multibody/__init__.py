"""Kinematic models: frames, forward kinematics, muscle paths and moment arms (Rust core), the
range-of-motion poses, the landmark-built TLEM leg, and discretised lines placed into a model.
"""
