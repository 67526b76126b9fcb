"""Ground motions: records, readers, the built-in FEMA P695 suites, scaling, spectra.

``readers``
    the :class:`Motion` class, AT2 / text readers and writer, the built-in
    FEMA P695 sets, loading and scaling.
``spectra``
    elastic response spectra.

The public names are re-exported here (``from rths.motions import load_motion``).
"""

from .readers import *  # noqa: F403
from .readers import __all__ as __all__
