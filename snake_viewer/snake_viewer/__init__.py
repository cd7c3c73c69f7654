"""snake_viewer: the live 3D operator page (viser) and display configs for the stack."""
