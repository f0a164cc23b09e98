// ESLint flat config for the dashboard: browser ES modules, one classic script (estop.js).
import js from "@eslint/js";
import globals from "globals";

export default [
  js.configs.recommended,
  {
    files: ["app/**/*.js"],
    languageOptions: {
      ecmaVersion: 2022,
      sourceType: "module",
      globals: { ...globals.browser },
    },
    rules: {
      "no-unused-vars": ["error", { argsIgnorePattern: "^_" }],
      "no-var": "error",
      "prefer-const": "error",
      eqeqeq: ["error", "always", { null: "ignore" }],
      "no-implicit-globals": "error",
      "max-len": ["error", { code: 120, ignoreStrings: true, ignoreTemplateLiterals: true }],
      "max-lines": ["error", { max: 250, skipComments: true, skipBlankLines: true }],
      "no-restricted-properties": ["error",
        { property: "innerHTML", message: "build DOM nodes with h() (app/dom.js)" },
        { property: "outerHTML", message: "build DOM nodes with h() (app/dom.js)" }],
      "no-restricted-syntax": ["error",
        { selector: "CallExpression[callee.property.name='insertAdjacentHTML']",
          message: "build DOM nodes with h() (app/dom.js)" }],
    },
  },
  {
    files: ["app/estop.js"],
    languageOptions: { sourceType: "script" },
  },
];
