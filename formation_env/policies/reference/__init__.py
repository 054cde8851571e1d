"""The paper's controller (Benzerrouk, Adouane, Lequievre, Martinet, IROS 2010) as a policy.

`ReferencePolicy` acts on each robot's own observation; `ReferenceParams` holds its gains,
margins and switches (module `params`, with the [P]/[X] source of each). The controller is one
numba source: per-robot functions named after the paper's equations (attraction, limit_cycle,
selection, law) run by one compiled loop over worlds and robots (driver).
"""

from .params import ReferenceParams
from .policy import MODES, PHASES, ReferencePolicy

__all__ = ["MODES", "PHASES", "ReferenceParams", "ReferencePolicy"]
