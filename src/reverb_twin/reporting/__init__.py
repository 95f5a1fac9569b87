"""Figures, markdown and reports drawn from results folders.

The paper's own sections (:mod:`.paper`) and the fixed-eta ablation's (:mod:`.ablation`)
register themselves with the generic report when this package is imported.
"""

from reverb_twin.reporting import ablation as ablation  # registers the ablation's section
from reverb_twin.reporting import paper as paper  # registers the paper's report sections
