"""Everything that writes the animator's data: correction keys and their ledger, bakes into a new
action or in place, and the records that give the keys back."""
