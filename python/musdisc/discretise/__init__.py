"""Muscle discretisation (Chapter 3): fit attachment areas, classify them, generate n lines of
action by a bundle map, their generalised force vector Y_n = A_n U_n, rank(A) and the
convergence over the line density. Depends only on the model, the I/O layer and the Rust core.
"""
