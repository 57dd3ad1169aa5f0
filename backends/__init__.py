"""Built-in backends of dsqn-sdk, installed as the import package ``dsqn_backends``.

Each backend module registers through the ``dsqn_sdk.backends`` entry-point
group (see pyproject.toml) and imports only the ``dsqn_sdk`` core, never
another backend. Importing this package imports no backend.
"""
