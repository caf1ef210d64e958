"""Component roles, their interfaces, status flags and the plugin registry.

- ``context``: ``SlamContext``, the object every operation receives;
- ``flags``: the standard flags and ``Flags``;
- ``roles``: one ``Protocol`` per role of the paper's Table I, and ``DataSource``;
- ``registry``: plugins found through entry points (``slamrt.<role>``), loaded and checked;
- ``componentset``: the configured components of a run, called by ``role.operation`` name.

Import each name from its submodule; the package imports nothing, so that reading the flags
(``slamrt validate``) does not load numpy or pydantic.
"""
