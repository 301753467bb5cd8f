"""What the viewport shows: the live preview of dynamic bones and shape keys, and the overlay's
numbers. It never writes into an action."""
