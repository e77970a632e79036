"""Contact: rigid walls and particle-particle penalty contact."""
