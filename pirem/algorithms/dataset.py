"""The training sets of the dynamics GPs, by their name before they moved below the store
(:mod:`pirem.dataset`, which the store's :func:`pirem.store.load_gp` reads too)."""
from ..dataset import *  # noqa: F401,F403
from ..dataset import __all__  # noqa: F401
