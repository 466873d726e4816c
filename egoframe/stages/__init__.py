"""Pipeline stages; each module has ``run(ctx)`` (see :class:`egoframe.pipeline_context.StageContext`)."""
