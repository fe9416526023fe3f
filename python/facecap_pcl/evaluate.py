# SPDX-License-Identifier: MIT
"""`facecap evaluate`'s names as they were: a re-export of :mod:`facecap_pcl.evaluation`, for existing scripts."""

from . import _core  # noqa: F401 - scripts and tests reach the core through this module
from .evaluation import *  # noqa: F401,F403
from .evaluation import __all__  # noqa: F401
from .evaluation.protocols import _fragment_identity  # noqa: F401 - read by the labeling tests
