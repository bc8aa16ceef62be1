"""Training recipes and scenarios shipped with pacp (installed as the data package ``pacp_configs``)."""
