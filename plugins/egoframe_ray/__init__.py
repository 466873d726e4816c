"""The ``ray`` executor: jobs as Ray tasks on an existing cluster or a local one."""
