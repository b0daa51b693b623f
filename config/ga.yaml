# Genetic algorithm, Table 2 of the paper (continuous GA of Haupt & Haupt).
population: 30         # Population Size
generations: 100       # Maximum iteration number
keep_fraction: 0.5     # Selection: fraction of the population kept each generation
mutation_rate: 0.2     # Mutation rate: ceil(0.2 * 29 * 6) = 35 gene re-draws per generation
target_cost: 1.0e-15   # Minimum Cost: stop once the best MSE is at or below this
lower: 0.0             # Range of parameters, every gain
upper: 200.0
