"""The embedded language-driving world on highway-env: scenarios, sensors, expert, recorder, infractions."""
