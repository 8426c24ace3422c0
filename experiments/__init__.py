"""Built-in experiments of atls (TOML configs), shipped as package data: ``importlib.resources.files("atls.experiments")``."""
