"""The test suite's root: its folder holds helpers every test folder imports (``shared_data``, ``net_helpers``)."""
