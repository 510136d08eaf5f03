"""FutureDuet: a World Action Model that decouples observation access from future supervision."""

from futureduet.configs import ConfigError, FutureDuetConfig, get_config, list_configs

__version__ = "0.1.0"


def __getattr__(name):  # lazy: importing the package must not pull torch-heavy modules
    if name == "FutureDuet":
        from futureduet.models.futureduet import FutureDuet

        return FutureDuet
    if name == "Policy":
        from futureduet.policy import Policy

        return Policy
    raise AttributeError(f"module 'futureduet' has no attribute {name!r}")


__all__ = ["ConfigError", "FutureDuet", "FutureDuetConfig", "Policy", "__version__", "get_config", "list_configs"]
