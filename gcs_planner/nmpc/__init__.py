"""The paper's NMPC (Martin et al. 2018, Sec. II.B, eq. 27) on CasADi/IPOPT.

Problem (:mod:`.problem`), transcription (:mod:`.transcription`), solver (:mod:`.solver`) and
warm start (:mod:`.warmstart`) are kept apart; :mod:`.standalone` closes the loop with the
truth model without MAVLink.
"""

from gcs_planner.nmpc.config import TRANSCRIPTIONS, IpoptOptions, NmpcConfig, nmpc_config_from_dict
from gcs_planner.nmpc.problem import NmpcProblem
from gcs_planner.nmpc.solver import NmpcError, NmpcSolution, NmpcSolver
from gcs_planner.nmpc.transcription import make_transcription
from gcs_planner.nmpc.warmstart import WarmStart

__all__ = [
    "IpoptOptions",
    "NmpcConfig",
    "TRANSCRIPTIONS",
    "nmpc_config_from_dict",
    "NmpcProblem",
    "NmpcError",
    "NmpcSolution",
    "NmpcSolver",
    "make_transcription",
    "WarmStart",
]
