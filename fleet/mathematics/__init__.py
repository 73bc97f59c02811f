"""The paper's mathematics, each equation in one named, documented function.

- :mod:`~fleet.mathematics.avoidance`: the avoidance function V_ij (2), its gradient and bound (22), pair search;
- :mod:`~fleet.mathematics.avoidance_kernel`: V and its coefficient, compiled: the one implementation (d ≤ r decided);
- :mod:`~fleet.mathematics.graph`: the communication graph, Laplacian, connection matrix S and SᵀS;
- :mod:`~fleet.mathematics.formation`: the formation energy ½k‖SX̃‖² and error;
- :mod:`~fleet.mathematics.observers`: the simple and advanced disturbance observers (p, δ̇, bounds η, cω);
- :mod:`~fleet.mathematics.theory`: the constants and bounds of Theorems 1-2 (c₁, c₂, c₃, r̄, g, ν).

The control law (14) and the observers' rates are evaluated by the controller's compiled
kernels (:mod:`fleet.controller.kernels`); ``tests/oracle.py`` keeps their readable form.
"""
