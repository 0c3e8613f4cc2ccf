import pytest


@pytest.fixture(scope="session")
def cache_dir(tmp_path_factory):
    """One P_beta cache for the session: the first DBS env calibrates (a few seconds), the
    others read it."""
    return tmp_path_factory.mktemp("real-gym-cache")
