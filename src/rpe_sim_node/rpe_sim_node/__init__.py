"""MuJoCo (Gymnasium) simulation node: acts with the latest published policy and publishes transitions, episode returns and evaluations."""
