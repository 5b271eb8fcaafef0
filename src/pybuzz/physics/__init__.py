"""Physical models for emulated flights: the analytic catenary payload model,
a mass-spring cloth tied to UAVs, seeded wind, the rotors' downwash, and a
Crazyflie body with its on-board position controller."""
from .catenary import CatenaryError, CatenaryPayload, HalfCatenary, payload_stiffness, solve_a
from .cloth import Cloth, ClothParams
from .downwash import Downwash
from .scene import FabricScene
from .uav import CrazyflieBody, CrazyflieParams
from .wind import CombinedWind, GustTrain, NoWind, OUTurbulence, SteadyWind

__all__ = ["CatenaryError", "CatenaryPayload", "HalfCatenary", "payload_stiffness", "solve_a",
           "Cloth", "ClothParams", "Downwash", "FabricScene", "CrazyflieBody", "CrazyflieParams", "CombinedWind",
           "GustTrain", "NoWind", "OUTurbulence", "SteadyWind"]
