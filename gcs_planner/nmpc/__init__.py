"""The paper's NMPC (Martin et al. 2018, Sec. II.B, eq. 27) on CasADi/IPOPT.

Problem (:mod:`.problem`), transcription (:mod:`.transcription`), solver (:mod:`.solver`) and
warm start (:mod:`.warmstart`) are kept apart; :mod:`.standalone` closes the loop with the
truth model without MAVLink.
"""

from .config import IpoptOptions, NmpcConfig, TRANSCRIPTIONS, nmpc_config_from_dict
from .problem import NmpcProblem
from .solver import NmpcError, NmpcSolution, NmpcSolver
from .transcription import make_transcription
from .warmstart import WarmStart

__all__ = [
    "IpoptOptions", "NmpcConfig", "TRANSCRIPTIONS", "nmpc_config_from_dict",
    "NmpcProblem", "NmpcError", "NmpcSolution", "NmpcSolver", "make_transcription", "WarmStart",
]
