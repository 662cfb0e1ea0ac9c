"""Actor processes: thin shells that wire sockets to the brain's pure components. Run as
`python -m deepnncar.actors NAME --runtime-dir DIR`; the supervisor starts them."""
