"""redres analysis: a bag (or a headless run) to series, metrics, verdict, plots and the study.

No rclpy: :mod:`redres_analysis.series` (bag or headless run → :class:`RunSeries`),
:mod:`redres_analysis.analysis` (its metrics and segments, the one metrics path),
:mod:`redres_analysis.bagverdict` (bag → facts → verdict), :mod:`redres_analysis.plots`,
:mod:`redres_analysis.study` (the seed's grid, claims and report).
"""
