"""Moved to :mod:`hide_registry.training.push_training`; this old import path is the same module object."""

import sys

from hide_registry.training import push_training as _moved

sys.modules[__name__] = _moved
