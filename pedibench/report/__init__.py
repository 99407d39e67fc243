"""Summaries, statistics, comparisons and exports, read from results only."""
