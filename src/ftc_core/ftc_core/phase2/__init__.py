"""Phase 2 (Section 4.3): drive joint i_nz cyclically so the coupling walks q_B to q_B^d.

* :mod:`.coupling` - the 2R reduction (Appendix I-II): constants, eq. 32, the one-cycle map.
* :mod:`.predictor` - the predictive law's one-cycle predictor and its on-line learning.
* :mod:`.identify` - the coupling identified on line from the measured motion.
* :mod:`.laws` - the paper's law (eqs. 17-23) and the predictive law.
"""

from .coupling import Coupling, coupling_constants, cycle_map_2r, eq32_delta, rk4_free
from .identify import IDENTIFICATION, CouplingIdentifier, IdentificationTuning
from .laws import PaperLaw, Phase2Config, Phase2Law, PredictiveLaw, PredictiveTuning
from .predictor import (LEARNING, ContinuousCyclePredictor, CyclePredictor, LearningTuning,
                        SampledCyclePredictor, fit_coast)

__all__ = ["Coupling", "coupling_constants", "cycle_map_2r", "eq32_delta", "rk4_free",
           "PaperLaw", "Phase2Config", "Phase2Law", "PredictiveLaw", "PredictiveTuning",
           "LEARNING", "ContinuousCyclePredictor", "CyclePredictor", "LearningTuning",
           "SampledCyclePredictor", "fit_coast", "IDENTIFICATION", "CouplingIdentifier",
           "IdentificationTuning"]
