"""The controller: what runs on a real fleet, seeing only measurements, its torques and its nominal models.

- :mod:`~fleet.controller.controller`: :class:`FleetController` (reset, then ``tau = ctrl(t, q, v)`` per tick);
- :mod:`~fleet.controller.law`: :class:`~fleet.controller.law.FleetLaw`, control law (14) and the observers
  on agent-stacked arrays (the one implementation, used by the simulator and the controller);
- :mod:`~fleet.controller.kernels`: its compiled loops; :mod:`~fleet.controller.gains`: the gains of (14).
"""

from .controller import FleetController

__all__ = ["FleetController"]
