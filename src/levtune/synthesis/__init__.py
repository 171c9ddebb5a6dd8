"""The design formulas: gains from the operating point (pure, vectorised)."""
