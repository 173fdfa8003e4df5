"""A spy on the planner's worker processes, for the tests that plan with ``processes``."""


def spy_parts(monkeypatch) -> list:
    """Record the parts of every call of the planner's ``_plan_parts``, calling through."""
    from tigrid.planning import planner

    calls, real = [], planner._plan_parts

    def spy(scenario, settings, parts, *args):
        calls.append(parts)
        return real(scenario, settings, parts, *args)

    monkeypatch.setattr(planner, "_plan_parts", spy)
    return calls
