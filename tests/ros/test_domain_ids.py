"""Each ROS test graph gets a ROS_DOMAIN_ID no other live test graph on the machine holds (issue 11:
ids taken from the process id let two test runs join each other's graph). The tests use their own
lock folder and ids, so that they neither see nor starve the test graphs of a concurrent run."""

import subprocess
import sys
import textwrap
from contextlib import ExitStack

import pytest

from ros_helpers import DOMAINS, HERE, LOCK_DIR, claimed_domain

IDS = range(30, 40)

CHILD = textwrap.dedent("""
    import sys
    from pathlib import Path
    sys.path.insert(0, sys.argv[1])
    from ros_helpers import claimed_domain
    with claimed_domain(timeout=30, domains=range(30, 40), lock_dir=Path(sys.argv[2])) as domain:
        print(domain, flush=True)
        sys.stdin.read()  # hold the id until the test closes our stdin
""")


def start_child(lock_dir):
    return subprocess.Popen([sys.executable, "-c", CHILD, str(HERE), str(lock_dir)], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)


def test_the_default_ids_and_folder():
    assert DOMAINS == range(10, 100) and LOCK_DIR.name == "snpd_ros_domains"


def test_one_process_never_gets_an_id_twice_while_held(tmp_path):
    with ExitStack() as stack:
        ids = [stack.enter_context(claimed_domain(domains=IDS, lock_dir=tmp_path)) for _ in range(5)]
        assert len(set(ids)) == 5 and all(d in IDS for d in ids)


def test_concurrent_processes_get_distinct_ids_and_only_free_ones(tmp_path):
    with ExitStack() as stack:
        # hold all ids but three, so that the processes must share what is left without colliding
        held = {stack.enter_context(claimed_domain(domains=IDS, lock_dir=tmp_path)) for _ in range(len(IDS) - 3)}
        children = [start_child(tmp_path) for _ in range(3)]
        try:
            got = [int(c.stdout.readline()) for c in children]
        finally:
            for c in children:
                c.stdin.close()
                c.wait(timeout=30)
        assert len(set(got)) == 3
        assert not set(got) & held
        assert set(got) | held == set(IDS)


def test_an_id_is_free_again_once_its_holder_ends(tmp_path):
    with ExitStack() as stack:
        held = {stack.enter_context(claimed_domain(domains=IDS, lock_dir=tmp_path)) for _ in range(len(IDS) - 1)}
        (last,) = set(IDS) - held
        for _ in range(2):  # the same last id, once the first child has let it go
            child = start_child(tmp_path)
            assert int(child.stdout.readline()) == last
            child.stdin.close()
            assert child.wait(timeout=30) == 0


def test_every_id_taken_is_a_clear_error_after_the_timeout(tmp_path):
    with ExitStack() as stack:
        for _ in range(len(IDS)):
            stack.enter_context(claimed_domain(domains=IDS, lock_dir=tmp_path))
        with pytest.raises(RuntimeError, match="every ROS domain id in 30..39"):
            with claimed_domain(timeout=0, domains=IDS, lock_dir=tmp_path):
                pass
