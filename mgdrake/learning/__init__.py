"""Learning the lifting policy: PPO (``ppo``), its rollout workers (``rollout``), the
curriculum (``curriculum``) and DAgger distillation into the vision student (``dagger``)."""
