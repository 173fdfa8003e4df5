"""tigrid: speed planning among moving obstacles on space/time graphs (Hwang & Ju 2002).

The layers, each importing only those before it: ``errors``/``files``/``runtime`` (base),
``model`` (scenario, geometry, plan files), ``check`` (verification, nominal conflicts),
``planning`` (STG, reachability, Eikonal solvers, trace, profile, planner), ``report``
(rendering only), ``study`` (benchmarks and scaling) and ``cli`` on top.
"""

from tigrid._version import __version__
from tigrid.errors import PlanFileError, ScenarioError
from tigrid.model.scenario import load_scenario

__all__ = ["PlanFileError", "ScenarioError", "__version__", "load_scenario", "plan"]


def __getattr__(name: str):
    # The planner pulls in Taichi; import it only when someone asks for it.
    if name == "plan":
        from tigrid.planning.planner import plan

        return plan
    raise AttributeError(f"module 'tigrid' has no attribute {name!r}")
