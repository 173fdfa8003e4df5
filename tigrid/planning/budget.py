"""Size guards: every STG and sample array is estimated before it is built.

A run may build grids of at most ``max_cells`` cells (``[planning] max_cells``,
``--max-cells``; default :data:`tigrid.model.settings.MAX_CELLS`) and sample arrays of at
most ``max_cells / SAMPLE_CELLS`` samples. Beyond that the scenario is refused with one
line that names the key responsible and a value that would fit, before any work is done.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from tigrid.errors import ScenarioError
from tigrid.model.geometry import Motion, desired_arrival, path_of
from tigrid.model.scenario import ObjectSpec, Scenario
from tigrid.model.settings import DEFAULT_CELLS, SAMPLE_CELLS, ObjectGrid, Settings
from tigrid.planning.stg import object_grid, relevant


def check_sizes(scenario: Scenario, settings: Settings, obj: ObjectSpec,
                obstacles: Sequence[Motion]) -> ObjectGrid:
    """Refuse (ScenarioError) an object whose STG or samples would exceed the budget;
    otherwise return its grid (:func:`tigrid.planning.stg.object_grid`).

    The STG of the whole path over the whole horizon bounds every leg's; the planner's
    finer retries are skipped when they would not fit (:func:`fits`).
    """
    where = f"{scenario.source}: object '{obj.name}'"
    budget = settings.max_cells
    grid = object_grid(settings, obj, obstacles)
    length = path_of(obj).length
    # Floats, not ints: an absurd scenario gives inf here, never an OverflowError.
    n_s = length / grid.ds + 1
    n_t = grid.horizon * obj.speed / grid.ds + 1
    cells = n_s * n_t
    if not cells <= budget:
        # Is the horizon too long even at the default resolution of DEFAULT_CELLS cells?
        coarse = (DEFAULT_CELLS + 1) * (grid.horizon * obj.speed * DEFAULT_CELLS / length + 1)
        horizon_fit = (budget / n_s - 2) * grid.ds / obj.speed
        if coarse > budget and horizon_fit > 0:
            hint = f"[planning] {_horizon_cause(settings, obj, obstacles)} <= {horizon_fit:.4g}"
        else:
            # cells ~ L H v0 / ds^2: the ds that fits.
            fit = math.sqrt(length * grid.horizon * obj.speed / budget) * 1.01
            key = "ds" if settings.ds else "ds (default: the path / 400, or half the " \
                                             "smallest radius)"
            hint = f"[planning] {key} >= {fit:.4g}"
        raise ScenarioError(f"{where}: its STG would have {cells:.3g} cells ({n_s:.3g} x "
                            f"{n_t:.3g}), more than max_cells = {budget:.3g}: set {hint}, or "
                            f"max_cells >= {cells:.3g} (--max-cells)")
    duration = grid.horizon + length / obj.v_max
    check_samples(where, duration, settings, "sample_dt")
    return grid


def check_samples(where: str, duration: float, settings: Settings, key: str) -> None:
    """Refuse a motion of ``duration`` seconds whose samples would exceed the budget."""
    limit = settings.max_cells / SAMPLE_CELLS
    count = duration / settings.sample_dt + 2
    if not count <= limit:
        raise ScenarioError(f"{where}: its samples would number {count:.3g} ({duration:.3g} s "
                            f"every sample_dt = {settings.sample_dt:g} s), more than "
                            f"max_cells / {SAMPLE_CELLS} = {limit:.3g}: set {key} so that "
                            f"fewer are needed (sample_dt >= "
                            f"{duration / (limit - 2):.3g}), or max_cells >= "
                            f"{count * SAMPLE_CELLS:.3g} (--max-cells)")


def check_obstacle(scenario: Scenario, settings: Settings, obj: ObjectSpec) -> None:
    """Refuse an obstacle whose nominal motion's samples would exceed the budget."""
    duration = path_of(obj).length / obj.speed
    check_samples(f"{scenario.source}: object '{obj.name}'", duration, settings,
                  "its speed or sample_dt")


def fits(settings: Settings, n_s: float, n_t: float) -> bool:
    """Whether a grid of ``n_s`` x ``n_t`` cells is within the budget."""
    return n_s * n_t <= settings.max_cells


def _horizon_cause(settings: Settings, obj: ObjectSpec, obstacles: Sequence[Motion]) -> str:
    """The key that sets the horizon: the given one, or what the default follows."""
    if settings.horizon:
        return "horizon"
    t0 = obj.start_time
    length = path_of(obj).length
    terms = {"horizon (default: twice the desired arrival; see path[].arrive)":
             2 * (desired_arrival(obj) - t0),
             "horizon (default: until the last obstacle that may come near has arrived; "
             "see the obstacles' speed)":
             max((o.t_end for o in obstacles if relevant(obj, o)), default=t0) - t0
             + length / obj.speed,
             "horizon (default: twice the nominal travel time; see speed)":
             2 * length / obj.speed}
    return max(terms, key=terms.get)
