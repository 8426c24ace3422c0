"""Built-in robot models of atls (MJCF), shipped as package data: ``importlib.resources.files("atls.models")``."""
