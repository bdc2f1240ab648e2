"""HTML reports with figures: the Chapter 3 convergence report, the Chapter 4 study report and
the walking report, on one base layout (``templates/base.html``).

Pages: :mod:`~musdisc.report.convergence` (``report.html`` of a convergence run),
:mod:`~musdisc.report.study` (``report.html`` of a study), :mod:`~musdisc.report.gait`
(``gait.html``). Their parts: :mod:`~musdisc.report.layout` (the jinja2 environment,
``render_page``, number formats), :mod:`~musdisc.report.run_data` and
:mod:`~musdisc.report.moments` (what a convergence run stored, and the moment numbers derived from
it), :mod:`~musdisc.report.convergence_tables` and :mod:`~musdisc.report.rom_tables` (table rows),
:mod:`~musdisc.report.figures` (matplotlib plumbing), :mod:`~musdisc.report.convergence_figures`,
:mod:`~musdisc.report.geometry_figure` and :mod:`~musdisc.report.study_figures` (the figures).
"""
