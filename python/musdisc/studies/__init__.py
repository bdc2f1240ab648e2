"""The thesis's studies on a dataset or a model: Chapter 3 (convergence of the discretisation),
Chapter 4 (discretised models and joint loads in walking), and the thesis's published numbers.
"""
