"""Moved to :mod:`hide_registry.training.hac`; this old import path is the same module object."""

import sys

from hide_registry.training import hac as _moved

sys.modules[__name__] = _moved
