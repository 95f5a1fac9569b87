"""Figures, markdown and reports drawn from results folders."""
