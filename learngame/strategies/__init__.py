"""Strategies: batched maps from a player's information set to its velocity command."""

from learngame.strategies.base import Flee, PurePursuit, Strategy
from learngame.strategies.registry import make_strategy, register, strategy_names

__all__ = ["Flee", "PurePursuit", "Strategy", "make_strategy", "register", "strategy_names"]
