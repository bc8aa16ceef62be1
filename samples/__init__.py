"""Sample images shipped with pacp (installed as the data package ``pacp_samples``); licences beside them."""
