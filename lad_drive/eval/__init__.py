"""Evaluation: open-loop metrics, leaderboard-1.0 scoring, closed-loop runs and reports."""
