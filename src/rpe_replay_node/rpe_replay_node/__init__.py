"""Replay node: stores transitions, keeps RPE-PER and baseline priorities, serves sampled batches through a service, rate-limits sampling; bag recorder."""
