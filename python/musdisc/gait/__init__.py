"""Walking analyses as OpenSim's tools define them: inputs (coordinates and loads processed as
OpenSim does), the pipeline (inverse dynamics, static optimisation, joint reaction) and the
body-matched TLEM leg.
"""
