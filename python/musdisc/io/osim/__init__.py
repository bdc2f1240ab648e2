"""OpenSim 4 model files: the reader (model description dict), the writer of discretised muscles
into a base model, and the writer of a whole model from a description."""
