"""Plan files without what differs from run to run (the stage and per-leg timings)."""


def untimed(plan: dict) -> dict:
    """``plan`` (a plan file's dict) without ``timings`` and each leg's ``profile_s``."""
    out = {key: value for key, value in plan.items() if key != "timings"}
    out["objects"] = [{**obj, "legs": [{k: v for k, v in leg.items() if k != "profile_s"}
                                       for leg in obj["legs"]]} if "legs" in obj else obj
                      for obj in plan["objects"]]
    return out
