"""Stage 4, analysis: metrics, sweeps (basin, Monte Carlo), compare, Table 1.

May import: model, controllers, simulation (result objects' to_csv / figure helpers import
pvtol_design.outputs lazily, only when called).
"""
