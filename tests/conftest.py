"""Suite-wide test settings.

``make test`` runs the suite on pytest-xdist workers, one per core (``--dist loadfile``: a
file's tests, and its module fixtures, stay on one worker, in order). Each worker then trains
on one torch thread, as the training protocol itself does: two workers each on torch's default
of one thread per core would share the cores at several times the cost."""
import os

import torch

if os.environ.get("PYTEST_XDIST_WORKER"):
    torch.set_num_threads(1)
