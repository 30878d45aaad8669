"""Moved to :mod:`hide_registry.training.checkpoint`; this old import path is the same module object."""

import sys

from hide_registry.training import checkpoint as _moved

sys.modules[__name__] = _moved
