//! The `.lalo` text format: lexer, parser and printer.
