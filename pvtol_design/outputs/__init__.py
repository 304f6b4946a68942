"""Stage 5, outputs: figures, animations, reports, generated C and atomic files.

Holds plotting (Figs 3-8 and the analyses' figures), open_air_plots (flights: true vs
estimated states, disturbances), animation, report (the HTML design report), interactive
(the notebook sliders), codegen (C99 of a controller) and files (atomic writes).
May import: every stage above (model, controllers, simulation, analysis).
"""
