"""Component roles, their interfaces, status flags and the plugin registry.

- ``context``: ``SlamContext``, the object every operation receives;
- ``flags``: the standard flags and ``Flags``;
- ``roles``: one ``Protocol`` per role of the paper's Table I, and ``DataSource``;
- ``registry``: plugins found through entry points (``slamrt.<role>``), loaded and checked;
- ``componentset``: the configured components of a run, called by ``role.operation`` name.
"""

from slamrt.components.componentset import ComponentBindings, ComponentSet
from slamrt.components.context import SlamContext
from slamrt.components.flags import STANDARD_FLAGS, Flags
from slamrt.components.registry import PluginInfo, discover, load_plugin, plugin_names
from slamrt.components.roles import ROLE_OPERATIONS, ROLE_PROTOCOLS, ROLES, FlagUpdates

__all__ = [
    "ROLES",
    "ROLE_OPERATIONS",
    "ROLE_PROTOCOLS",
    "STANDARD_FLAGS",
    "ComponentBindings",
    "ComponentSet",
    "FlagUpdates",
    "Flags",
    "PluginInfo",
    "SlamContext",
    "discover",
    "load_plugin",
    "plugin_names",
]
