"""Figures, matplotlib's object API only (no pyplot state), imported where they are drawn.

* :mod:`~mes_bench.plotting.figure`: canvas, saving, palette;
* :mod:`~mes_bench.plotting.maps`: instance maps with tours, one tour's profiles;
* :mod:`~mes_bench.plotting.partition`: communication groups (the paper's Fig. 1);
* :mod:`~mes_bench.plotting.paper`: the reproduction's learning curves;
* :mod:`~mes_bench.plotting.scale`: the scale study.
"""
