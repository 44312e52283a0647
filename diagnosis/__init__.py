"""bearingsim diagnosis: learning, evaluation, transfer and real-data import."""
