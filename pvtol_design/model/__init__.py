"""Stage 1, the model: parameters, the sympy derivation and its generated numeric form, blocks.

Holds params, symbolic (sympy only), generated (the checked-in numeric product of symbolic),
numeric (the one sympy -> numpy boundary), blocks (the kernel machinery), plant, actuator, flat,
environment (wind, gusts: the disturbance sources).
May import: nothing else of pvtol_design (it is the first stage).
"""
