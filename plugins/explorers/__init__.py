"""Built-in etgl strategies, registered through entry points like any third-party plugin."""
