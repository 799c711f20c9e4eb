"""Suite-wide test settings.

``make test`` runs the suite on pytest-xdist workers, one per core (``--dist loadfile``: a
file's tests, and its module fixtures, stay on one worker, in order). Each worker then trains
on one torch thread, as the training protocol itself does: two workers each on torch's default
of one thread per core would share the cores at several times the cost."""
import os

import pytest
import torch

if os.environ.get("PYTEST_XDIST_WORKER"):
    torch.set_num_threads(1)


#: the longest test files, longest first (the CPU seconds of each file's tests, the processes
#: they start included, on one worker that ran every file: Ray backend 97 s, hypotheses 88 s,
#: suite 64 s, generalize 41 s, train 32 s, paper and compare 30 s, score 29 s, batched eval
#: 29 s, registry 27 s, optimum 26 s, seed batch 18 s, vector 14 s, learning 14 s; about 600 s
#: in all). ``--dist loadfile`` hands files to the workers in collection order, and with these
#: last in the alphabet one worker ran on alone at the end: given first, the short files fill
#: the gaps (longest first scheduling).
LONGEST_FIRST = ("experiments/test_ray_backend.py", "experiments/test_hypotheses.py",
                 "experiments/test_suite.py", "experiments/test_generalize.py",
                 "experiments/test_train.py", "experiments/test_paper_compare.py",
                 "experiments/test_score.py", "experiments/test_batched_eval.py",
                 "envs/test_registry.py", "experiments/test_optimum.py",
                 "experiments/test_seed_batch.py", "envs/test_vector.py",
                 "experiments/test_learning.py")


def pytest_collection_modifyitems(items):
    """Run the files of ``LONGEST_FIRST`` first, in that order; each file's tests keep their
    order, and the other files theirs."""
    def rank(item):
        path = item.nodeid.split("::")[0].removeprefix("tests/")
        return LONGEST_FIRST.index(path) if path in LONGEST_FIRST else len(LONGEST_FIRST)
    items.sort(key=rank)  # stable


@pytest.fixture(scope="module")
def one_thread():
    """Training runs on one torch thread (as experiments/protocols/train.py does); tiny networks
    on several threads of a loaded machine are 20x slower. A module asks for it with
    ``pytestmark = pytest.mark.usefixtures("one_thread")``."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
