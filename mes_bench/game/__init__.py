"""The data-collection game: utilities as strategy objects, the game over table rows
(:mod:`~mes_bench.game.game`) and over routes (:mod:`~mes_bench.game.routes`, through the route
oracle), equilibrium analysis."""

from mes_bench.game.game import Game
from mes_bench.game.routes import OutOfTime, RouteGame
from mes_bench.game.utilities import RULES, UTILITIES, Utility, utility_rule

__all__ = ["Game", "OutOfTime", "RULES", "RouteGame", "UTILITIES", "Utility", "utility_rule"]
