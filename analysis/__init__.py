"""chebdiff analysis: the error report, the paper's figures and the studies behind them.

Measures what the core (:mod:`precompute`) computes, against Method BR and the paper;
runs outside Blender only and is left out of the extension. It imports ``precompute``;
nothing in ``precompute`` or ``chebdiff_addon`` imports it.
Command line: ``python -m analysis report|figures``.
"""
