"""The verdict engine: statistics, contrasts and their families, the one rule, exact power
and plans, looks in rounds, the aggregate across categories, the paper check."""
