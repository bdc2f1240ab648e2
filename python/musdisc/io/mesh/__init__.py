"""Bone and muscle surfaces: legacy VTK, VTP and trimesh formats, volumes and surface samples."""
