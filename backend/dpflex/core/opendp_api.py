"""The parts of OpenDP the core uses, imported from their own modules.

``opendp.prelude`` gathers the same names but also imports OpenDP's scikit-learn, polars
and numpy extras (about 0.9 s, most of a worker's start-up); these modules take about
0.08 s. Use it as ``from dpflex.core import opendp_api as dp``: ``dp.m``, ``dp.c`` and
the names below are the prelude's own objects. Any other prelude name is looked up in
``opendp.prelude`` on first use.
"""

from __future__ import annotations

import importlib
from typing import Any

from opendp import combinators as c
from opendp import measurements as m
from opendp.domains import atom_domain, vector_domain
from opendp.metrics import absolute_distance, l1_distance, l2_distance
from opendp.mod import Measurement, OpenDPException, binary_search, enable_features

__all__ = ["Measurement", "OpenDPException", "absolute_distance", "atom_domain",
           "binary_search", "c", "enable_features", "l1_distance", "l2_distance", "m",
           "vector_domain"]


def __getattr__(name: str) -> Any:
    return getattr(importlib.import_module("opendp.prelude"), name)
