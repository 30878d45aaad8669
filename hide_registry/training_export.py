"""Moved to :mod:`hide_registry.training.export`; this old import path is the same module object."""

import sys

from hide_registry.training import export as _moved

sys.modules[__name__] = _moved
