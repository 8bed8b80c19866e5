"""The recipe tables of ``alice_il.experts.training.recipes`` that ``alice_il.experts`` exports."""

from alice_il.experts.training.recipes import PAPER_DQN, RECIPES

__all__ = ["PAPER_DQN", "RECIPES"]
