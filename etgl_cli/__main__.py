from etgl_cli.cli import main

main()
