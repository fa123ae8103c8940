"""Sub-commands of the ``hopper`` command line; each module has ``register(subparsers)``."""
