"""Checks that run before anything changes: the context, targets, key values and the budget."""
