"""Stage 4, analysis: metrics, margins, sampling limits, sweeps (basin, Monte Carlo, checkpoints),
compare, Table 1, and open_air (wind offsets, RMS tables, the noise Monte Carlo).

May import: model, controllers, simulation (result objects' to_csv / figure helpers import
pvtol_design.outputs lazily, only when called).
"""
