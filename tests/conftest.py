import pytest


@pytest.fixture(scope="session")
def default_throw():
    from throwing_env.env import default_throw

    return default_throw()
