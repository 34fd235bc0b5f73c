"""The data-collection game: utilities as strategy objects, the game, equilibrium analysis."""

from mes_bench.game.game import Game
from mes_bench.game.utilities import RULES, UTILITIES, Utility, utility_rule

__all__ = ["Game", "RULES", "UTILITIES", "Utility", "utility_rule"]
