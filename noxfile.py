"""Developer sessions: `nox` runs the tests and the linter; `nox -l` lists them."""

from pathlib import Path

import nox

nox.options.sessions = ["tests", "lint"]
nox.options.reuse_existing_virtualenvs = True

PYPROJECT = nox.project.load_toml("pyproject.toml")


@nox.session
def tests(session: nox.Session) -> None:
    """Run the test suite (pytest; extra arguments go to pytest)."""
    session.install("-e", ".[test]")
    session.run("pytest", "-q", *session.posargs)


@nox.session
def lint(session: nox.Session) -> None:
    """Lint the package and the tests with ruff (extra arguments go to ruff check)."""
    # Only the linter: the `lint` extra from pyproject, without the package's heavy deps.
    session.install(*PYPROJECT["project"]["optional-dependencies"]["lint"])
    session.run("ruff", "check", "tigrid", "tests", "noxfile.py", *session.posargs)


@nox.session(default=False)
def report(session: nox.Session) -> None:
    """Write an HTML report for every scenario in scenarios/ into reports/."""
    session.install("-e", ".")
    for scenario in sorted(Path("scenarios").glob("*.toml")):
        # Exit 3 (an infeasible object) still writes its report.
        session.run("tigrid", "report", str(scenario), *session.posargs, success_codes=[0, 3])


@nox.session(default=False)
def scaling(session: nox.Session) -> None:
    """Run a small scaling study into reports/scaling/ (arguments go to `tigrid scale`)."""
    session.install("-e", ".[test]")  # scikit-fmm, the outside reference, is a test extra
    session.run("tigrid", "scale", *(session.posargs or ["--sizes", "128,256,512",
                                                         "--repeats", "3"]))


@nox.session(default=False)
def batch(session: nox.Session) -> None:
    """Run a small batch study on 2 Dask workers into reports/batch/ (args go to `tigrid batch`)."""
    session.install("-e", ".")
    session.run("tigrid", "batch", *(session.posargs or [
        "--generate", "crossing", "--count", "20", "--param", "a_max=2,4,8",
        "--workers", "2", "-o", "reports/batch"]))


@nox.session(default=False)
def mutants(session: nox.Session) -> None:
    """Deliberate faults in the verifier (tests/mutants.py): each must fail its tests."""
    session.install("-e", ".[test]")
    session.run("python", "tests/mutants.py")
