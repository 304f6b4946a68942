"""Stage 5, outputs: figures and atomic files.

May import: every stage above (model, controllers, simulation, analysis).
"""
