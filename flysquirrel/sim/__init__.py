"""Pure batched torch physics and control: no RL in here (imports nothing from env or learn)."""
