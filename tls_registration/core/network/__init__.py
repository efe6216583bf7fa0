"""The network of one acquisition: every scan and registration with its status, and the periodic
block adjustment (core/adjustment/) that turns pairwise registrations into adjusted poses with
stationing accuracy, partial redundancies, data snooping and a global test (the guide's 6.2-6.3).

Statuses (see core/scan.py): a scan is ``pending`` until adjusted, ``registered`` when its pose is
controlled, ``flagged`` when a quality test asks for a check (dead end, a registration removed as a
blunder, stationing accuracy worse than required) and ``failed`` (never in the network) with the
reason. A registration is ``accepted``, ``flagged`` (ICP or adjustment asks for a check: weak
direction, prior disagreement, uncontrolled), ``removed`` (data snooping) or ``rejected`` (ICP).
"""

from .config import DATUMS, AdjustmentConfig
from .network import Network
from .state import NetworkState, RegistrationState, ScanState

__all__ = ["DATUMS", "AdjustmentConfig", "Network", "NetworkState", "RegistrationState", "ScanState"]
