"""Browser views of a fleet on Meshcat: a live scene and self-contained replays.

- :class:`FleetScene`: every agent's URDF at its base placement, the r and R
  spheres (discs for planar fleets) around each avoidance point, the
  communication graph, the master's target and fading traces of the tracked
  points; ``show`` draws one instant.
- :func:`serve`: a live :class:`FleetScene` on a new server bound to 127.0.0.1.
- :func:`write_replay` / :func:`replay_from_run`: one HTML file with the whole
  run as a looping animation, under a size limit, that opens offline.

Only this package imports meshcat.
"""

import warnings

# meshcat's server imports zmq.eventloop.ioloop, which pyzmq >= 17 deprecates: a library's chatter,
# not the user's business (it made 'fleet replay' print two lines for one error)
warnings.filterwarnings("ignore", message="zmq.eventloop.ioloop is deprecated", category=DeprecationWarning)

from .live import scene_for_system, serve  # noqa: E402
from .replay import replay_from_run, write_replay  # noqa: E402
from .scene import FleetScene, Track  # noqa: E402
from .server import MeshcatServer  # noqa: E402

__all__ = [
    "FleetScene",
    "MeshcatServer",
    "Track",
    "replay_from_run",
    "scene_for_system",
    "serve",
    "write_replay",
]
