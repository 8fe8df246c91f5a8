"""One catching episode: the method (a composition of stages) and the closed-loop step."""
