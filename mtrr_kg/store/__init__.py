"""Graph back ends, the relational history, and the batched writer between them."""
