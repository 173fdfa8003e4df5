"""tigrid: speed planning among moving obstacles on space/time graphs (Hwang & Ju 2002).

The layers, each importing only those before it: ``errors``/``files``/``runtime`` (base),
``model`` (scenario, geometry, plan files), ``check`` (verification, nominal conflicts),
``planning`` (STG, reachability, Eikonal solvers, trace, profile, planner), ``pipeline``
(plan or load, verify, measure: :func:`run`), ``report`` (rendering a run only),
``study`` (benchmarks and scaling) and ``cli`` on top.
"""

from tigrid._version import __version__
from tigrid.errors import PlanFileError, ScenarioError
from tigrid.model.scenario import load_scenario

__all__ = ["PlanFileError", "ScenarioError", "__version__", "load_scenario", "plan", "report",
           "run"]


def __getattr__(name: str):
    # The planner pulls in Taichi and the report matplotlib; import them only when asked.
    if name == "plan":
        from tigrid.planning.planner import plan

        return plan
    if name == "run":
        from tigrid.pipeline import run

        return run
    if name == "report":
        from tigrid.report.scenario import build_report

        return build_report
    raise AttributeError(f"module 'tigrid' has no attribute {name!r}")
