"""TAGA policy networks (rsl-rl 5.5 model classes).

Train configs name them as ``"taga.modules.actor:TagaActor"`` and ``"taga.modules.critic:TagaCritic"``.
"""

from taga.modules.actor import TagaActor, TagaNet
from taga.modules.config import VARIANTS, TagaConfig, TagaCriticConfig
from taga.modules.critic import TagaCritic
from taga.modules.export import export_actor

__all__ = ["TagaActor", "TagaCritic", "TagaNet", "TagaConfig", "TagaCriticConfig", "VARIANTS", "export_actor"]
