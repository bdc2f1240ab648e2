"""musdisc: discretise skeletal muscles into many lines of action and measure their effect.

SI units inside (m, N, rad, Pa). See README.md for the method and the command line.
"""

from __future__ import annotations

__version__ = "0.1.0"
