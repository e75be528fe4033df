"""crover_opt: the reference implementation of C-ROVER.

C-ROVER is a closed-loop hierarchical planner for robot swarms: a macroscopic MPC over
Gaussian-mixture weights with CVaR collision-risk constraints (solved by OptiGMM), and a
microscopic distributed MPC per robot.  Equation numbers in docstrings refer to the paper
(``shared/paper/C-ROVER.md``).
"""

__version__ = "0.1.0"
