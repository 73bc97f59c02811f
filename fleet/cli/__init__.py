"""The ``fleet`` command (``python -m fleet``): :func:`main` (:mod:`~fleet.cli.main`), runs (:mod:`~fleet.cli.run`)."""

from .main import main

__all__ = ["main"]
