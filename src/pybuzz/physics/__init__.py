"""Physical models for emulated flights: the analytic catenary payload model,
a mass-spring cloth tied to UAVs, seeded wind, and a Crazyflie body with its
on-board position controller."""
from .catenary import CatenaryError, CatenaryPayload, HalfCatenary, payload_stiffness, solve_a
from .cloth import Cloth, ClothParams
from .scene import FabricScene
from .uav import CrazyflieBody, CrazyflieParams
from .wind import CombinedWind, GustTrain, NoWind, OUTurbulence, SteadyWind

__all__ = ["CatenaryError", "CatenaryPayload", "HalfCatenary", "payload_stiffness", "solve_a",
           "Cloth", "ClothParams", "FabricScene", "CrazyflieBody", "CrazyflieParams", "CombinedWind",
           "GustTrain", "NoWind", "OUTurbulence", "SteadyWind"]
