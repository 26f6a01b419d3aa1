"""Networks and language embeddings shared by the learner, the actors and evaluation."""
