"""Stage 2, controllers: pole placement, the paper's algorithms, LQR, tracking, estimators.

Holds design (gains for any pole set), algorithms (Algorithms 1-3 as blocks), lqr, tracking,
and estimators (measurements, the Kalman filter and the EKF, the flight-computer blocks).
May import: pvtol_design.model (and tracking.track runs a simulation lazily, see its docstring).
"""
