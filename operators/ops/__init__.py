"""The operators (thin: check, call one side, report), their progress, history and markers."""
