# Artificial bee colony, Table 4 of the paper (Karaboga's algorithm).
colony_size: 40        # Colony Size: 20 employed bees + 20 onlookers = 20 food sources
cycles: 100            # Maximum iteration number
limit: 5               # Limit: failures before a source is abandoned
max_scouts: 1          # scouts per cycle
variant: sequential    # sequential (Karaboga, one evaluation after another) | batched
target_cost: 0.0       # stop once the best MSE is at or below this (0: never)
lower: 0.0             # Range of parameters, every gain
upper: 200.0
