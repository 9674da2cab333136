"""Test configuration: float64 and strict dtype promotion (catches silent precision loss)."""

import jax

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", "strict")


def pytest_collection_modifyitems(config, items):
    """Tests marked ``slow`` first (stable sort, otherwise in file order).

    The suite runs on two pytest-xdist workers, which take tests in this order: started
    first, the sixteen long ones (15–40 s each) spread over both workers instead of
    leaving one of them finishing the last while the other idles.
    """
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)
