"""HTML reports with figures: the Chapter 3 convergence report, the Chapter 4 study report and
the walking report, on one base layout."""
