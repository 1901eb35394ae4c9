// Login: username and password to POST /api/auth/login; emits login:submit, shows errors given.
export class LoginForm extends HTMLElement {
  connectedCallback() {
    if (this.childElementCount) return;
    this.innerHTML = `
      <form class="login" aria-label="log in">
        <h2>Log in</h2>
        <label>User <input name="username" autocomplete="username" required></label>
        <label>Password <input name="password" type="password" autocomplete="current-password" required></label>
        <button type="submit">Log in</button>
        <p class="login-error" role="alert"></p>
      </form>`;
    this.querySelector("form").addEventListener("submit", (e) => {
      e.preventDefault();
      const form = e.target;
      this.dispatchEvent(
        new CustomEvent("login:submit", {
          bubbles: true,
          detail: { username: form.username.value, password: form.password.value },
        }),
      );
    });
  }

  update(error) {
    if (!this.childElementCount) return;
    this.querySelector(".login-error").textContent = error ?? "";
  }
}

customElements.define("sl-login-form", LoginForm);
