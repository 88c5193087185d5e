import lightning  # noqa: F401  (imported before any test captures stderr: see below)
import pytest
import torch

# Lightning attaches a logging handler to the sys.stderr of the moment it is first imported. The
# command line imports it only when a command runs (``selseg --help`` stays light), which inside
# a test is pytest's capture of stderr, closed after that test; importing it here binds the
# handler to the real stderr, as a user's process does.


@pytest.fixture(autouse=True)
def _single_thread_determinism():
    torch.manual_seed(0)
    yield
