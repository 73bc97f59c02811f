"""The controller: what runs on a real fleet, seeing only measurements, its torques and its nominal models.

- :mod:`~fleet.controller.spec`: :class:`~fleet.controller.spec.FleetSpec` (frozen: the fleet as the controller
  knows it), :class:`~fleet.controller.spec.AgentSpec`, :class:`~fleet.controller.spec.FormationSpec`;
  :mod:`~fleet.controller.layout`: :class:`~fleet.controller.layout.Layout` (slices, padding, point owners);
- :mod:`~fleet.controller.controller`: :class:`FleetController` (reset, then ``tau = ctrl(t, q, v)`` per tick);
- :mod:`~fleet.controller.law`: :class:`~fleet.controller.law.FleetLaw`, control law (14) and the observers
  on agent-stacked arrays (the one implementation, used by the simulator and the controller);
- :mod:`~fleet.controller.kernels`: its compiled loops; :mod:`~fleet.controller.gains`: the gains of (14).

Nothing here imports :mod:`fleet.plant` or :mod:`fleet.loop` (``tests/test_layout.py``).
"""

__all__ = ["FleetController"]


def __getattr__(name: str):
    """``FleetController`` on first use: importing ``fleet.controller.gains`` does not compile kernels."""
    if name == "FleetController":
        from .controller import FleetController

        return FleetController
    raise AttributeError(f"module 'fleet.controller' has no attribute {name!r}")
