"""Where cache entries pickled before the sweep was split (issue 33) find their classes: a
mapping stage entry holds :class:`Chain` objects under this module's name. Import from
:mod:`pipeline.geometry.sweep` instead."""

from pipeline.geometry.sweep.chain import Chain, ChainSchedule

__all__ = ["Chain", "ChainSchedule"]
