"""Make the repository root importable when the project is not installed."""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from hypothesis import HealthCheck, settings  # noqa: E402

# The suite runs on loaded machines (two workers on two cores): how long drawing
# an example takes says nothing about the code under test.
settings.register_profile("loaded", suppress_health_check=[HealthCheck.too_slow])
# CI runs the same examples every time (no flaky first sightings there);
# locally, hypothesis explores as usual.
settings.register_profile("ci", parent=settings.get_profile("loaded"), derandomize=True, print_blob=True)
settings.load_profile("ci" if __import__("os").environ.get("CI") else "loaded")


@__import__("pytest").fixture(scope="session")
def planned(tmp_path_factory, worker_id):
    """``planned(name) -> (task, space, SynthesisResult)``: a reference task planned (and certified) once per
    test run, shared by every module (the results are frozen values: nothing may change them).

    Parallel workers share the plans through files in the run's temporary directory: the first worker to
    need a task plans it under a lock, the others wait for it and read it."""
    import fcntl
    import pickle

    from finemotion.core.geometry import build_free_space
    from finemotion.core.synthesis import synthesize
    from tests.geometries import load_example

    shared = None if worker_id == "master" else tmp_path_factory.getbasetemp().parent / "planned"
    cache = {}

    def plan(name: str):
        task = load_example(name)
        space = build_free_space(task)
        return task, space, synthesize(task, space=space)

    def shared_plan(name: str):
        shared.mkdir(exist_ok=True)
        path = shared / f"{name}.pickle"
        with open(shared / f"{name}.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            if path.exists():
                return pickle.loads(path.read_bytes())
            value = plan(name)
            tmp = path.with_suffix(".tmp")
            tmp.write_bytes(pickle.dumps(value))
            tmp.replace(path)
            return value

    def get(name: str):
        if name not in cache:
            cache[name] = plan(name) if shared is None else shared_plan(name)
        return cache[name]

    return get


#: The longest test files (seconds of test time on a 2-core machine, measured with
#: ``--durations=0``), started first so that the parallel workers (``make test``
#: distributes whole files) finish together instead of one waiting on a long file
#: picked up last.  A file not listed keeps its place after these.
LONG_FILES = (
    "test_certify.py",
    "test_synthesis.py",
    "test_certify_mutants.py",
    "test_checker_adversarial.py",
    "test_scale.py",
    "test_tolerances.py",
    "test_service_e2e.py",
    "test_tolerance_rpc.py",
    "test_cli_plan.py",
    "test_wheel.py",
    "test_position_planner.py",
    "test_service_hardening.py",
    "test_layering.py",
    "test_batch.py",
    "test_cli.py",
    "test_level_skipping.py",
    "test_edr.py",
    "test_position_termination.py",
    "test_tolerance_design.py",
    "test_doctests.py",
    "test_closedloop_worlds.py",
    "test_simulate.py",
)


def pytest_collection_modifyitems(items):
    rank = {name: i for i, name in enumerate(LONG_FILES)}
    items.sort(key=lambda item: rank.get(item.path.name, len(LONG_FILES)))
