"""Base algorithms (registered under ``etgl.algorithms``)."""
