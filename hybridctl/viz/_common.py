"""What every part of the viewer shares: the one gate to the optional meshcat extra, and where output goes.

meshcat (and the msgpack, ZeroMQ and Pinocchio-visualiser modules that come with it) is the ``viz``
extra. :func:`_meshcat` is the only place in :mod:`hybridctl.viz` that imports it; everything else
takes the modules from the namespace it returns, so a missing extra is always the same
:class:`~hybridctl.errors.OptionalDependencyError` naming the pip command.
"""

from __future__ import annotations

import sys
import types
import warnings

from ..errors import OptionalDependencyError

#: What to run when meshcat is missing.
INSTALL_HINT = 'pip install "hybridctl[viz]"'
#: Default for ``out=`` arguments: ``sys.stdout`` as it is at call time (so pytest's capture sees it).
STDOUT = "stdout"


def _meshcat() -> types.SimpleNamespace:
    """The meshcat modules the viewer uses, or OptionalDependencyError saying how to install them.

    Returns
    -------
    types.SimpleNamespace
        ``meshcat``, ``geometry`` (meshcat.geometry), ``animation`` (meshcat.animation),
        ``transformations`` (meshcat.transformations), ``umsgpack``, ``zmq`` and
        ``MeshcatVisualizer`` (pinocchio.visualize).

    Raises
    ------
    OptionalDependencyError
        One of them cannot be imported (the message names the pip extra).
    """
    try:
        with warnings.catch_warnings():  # meshcat imports zmq.eventloop.ioloop, deprecated since pyzmq 17
            warnings.simplefilter("ignore", DeprecationWarning)
            import meshcat
        import meshcat.animation
        import meshcat.geometry
        import meshcat.transformations
        import umsgpack
        import zmq
        from pinocchio.visualize import MeshcatVisualizer
    except ImportError as exc:
        raise OptionalDependencyError(
            f"hybridctl.viz needs the meshcat package, which is not installed ({exc}); "
            f"install it with: {INSTALL_HINT}"
        ) from exc
    return types.SimpleNamespace(
        meshcat=meshcat,
        geometry=meshcat.geometry,
        animation=meshcat.animation,
        transformations=meshcat.transformations,
        umsgpack=umsgpack,
        zmq=zmq,
        MeshcatVisualizer=MeshcatVisualizer,
    )


def _out(out):
    """``out`` itself, or ``sys.stdout`` as it is now when ``out`` is :data:`STDOUT`."""
    return sys.stdout if isinstance(out, str) and out == STDOUT else out


__all__ = ["INSTALL_HINT", "STDOUT"]
